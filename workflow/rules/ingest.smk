rule synthesize_scene:
    output:
        scene=directory("results/{dataset}/scene"),
    log:
        "logs/synthesize_scene/{dataset}.log",
    benchmark:
        "benchmarks/synthesize_scene/{dataset}.tsv"
    threads: threads_of("synthesize_scene")
    resources:
        **resources_of("synthesize_scene"),
    params:
        options=step_options("synthetic", seed=True),
    script:
        "../scripts/synthesize_scene.py"


# Ingestion owns results/{dataset}/dataset/ whole and always writes every file below (empty
# tables where the dataset has no intrinsics or ground truth; dataset.json says which hold
# data), so that each file a later stage reads is a declared output here.
rule ingest:
    input:
        source=ingest_source,
    output:
        split="results/{dataset}/dataset/split.csv",
        cameras="results/{dataset}/dataset/cameras.csv",
        gt_poses="results/{dataset}/dataset/gt_poses.csv",
        scanner="results/{dataset}/dataset/scanner.ply",
        images=directory("results/{dataset}/dataset/images"),
        meta="results/{dataset}/dataset/dataset.json",
    log:
        "logs/ingest/{dataset}.log",
    benchmark:
        "benchmarks/ingest/{dataset}.tsv"
    threads: threads_of("ingest")
    resources:
        **resources_of("ingest"),
    params:
        options=step_options(seed=True, extra=ingest_options),
        root=dataset_root,  # the folder the format reader reads, inside the source
        listing=source_listing,  # a local folder's files and sizes: a new photo re-ingests
    script:
        "../scripts/ingest.py"
