rule train_pairs:
    input:
        features=features3d_for_training,
        model=model_input,
        database="results/{dataset}/sparse/database.db",
        split="results/{dataset}/dataset/split.csv",
    output:
        pairs="results/{dataset}/train/pairs.npz",
        report="results/{dataset}/train/pairs.json",
    log:
        "logs/train_pairs/{dataset}.log",
    benchmark:
        "benchmarks/train_pairs/{dataset}.tsv"
    threads: threads_of("train_pairs")
    resources:
        **resources_of("train_pairs"),
    params:
        options=step_options("train_pairs", seed=True),
    script:
        "../scripts/train_pairs.py"
