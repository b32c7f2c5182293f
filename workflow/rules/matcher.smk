rule train_matcher:
    input:
        features=features3d_for_training,
        pairs="results/{dataset}/train/pairs.npz",
        pairs_report="results/{dataset}/train/pairs.json",
    output:
        matcher="results/{dataset}/model/matcher.joblib",
        validation="results/{dataset}/model/validation.json",
    log:
        "logs/train_matcher/{dataset}.log",
    benchmark:
        "benchmarks/train_matcher/{dataset}.tsv"
    threads: threads_of("train_matcher")
    resources:
        **resources_of("train_matcher"),
    params:
        options=step_options("matcher", seed=True),
    script:
        "../scripts/train_matcher.py"
