rule features3d:
    input:
        map="results/{dataset}/dense/map.ply",
        model=model_input,
        split="results/{dataset}/dataset/split.csv",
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
            "sparse",
            keys={"sparse": ["max_image_size"]},
            extra=lambda wc: {"detector": wc.detector, "descriptor": wc.descriptor},
        ),
    script:
        "../scripts/features3d.py"
