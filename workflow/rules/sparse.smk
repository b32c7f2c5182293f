rule sparse:
    input:
        unpack(ground_truth_for_alignment),
        split="results/{dataset}/dataset/split.csv",
        cameras="results/{dataset}/dataset/cameras.csv",
        images="results/{dataset}/dataset/images",
        meta="results/{dataset}/dataset/dataset.json",
    output:
        model=directory("results/{dataset}/sparse/model"),
        database="results/{dataset}/sparse/database.db",
        unregistered="results/{dataset}/sparse/unregistered.txt",
        alignment="results/{dataset}/sparse/alignment.json",
    log:
        "logs/sparse/{dataset}.log",
    benchmark:
        "benchmarks/sparse/{dataset}.tsv"
    threads: threads_of("sparse")
    resources:
        **resources_of("sparse"),
    params:
        options=step_options(
            "sparse",
            "align",
            "deterministic",
            seed=True,
            keys={"align": ALIGN_GT_KEYS},
        ),
    script:
        "../scripts/sparse.py"
