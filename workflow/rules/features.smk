rule features3d:
    input:
        map="results/{dataset}/dense/map.ply",
    output:
        features="results/{dataset}/features3d/{detector}_{descriptor}.npz",
        report="results/{dataset}/features3d/{detector}_{descriptor}.json",
    log:
        "logs/features3d/{dataset}_{detector}_{descriptor}.log",
    benchmark:
        "benchmarks/features3d/{dataset}_{detector}_{descriptor}.tsv"
    threads: threads_of("features3d")
    resources:
        **resources_of("features3d"),
    params:
        options=step_options(
            "features3d",
            extra=lambda wc: {"detector": wc.detector, "descriptor": wc.descriptor},
        ),
    script:
        "../scripts/features3d.py"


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
        options=step_options("pairs", seed=True),
    script:
        "../scripts/train_pairs.py"
