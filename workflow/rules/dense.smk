rule dense_mvs:
    input:
        model="results/{dataset}/sparse/model",
        split="results/{dataset}/dataset/split.csv",
        images="results/{dataset}/dataset/images",
    output:
        fused="results/{dataset}/dense/fused.ply",
        vis="results/{dataset}/dense/fused.ply.vis",
        fused_images="results/{dataset}/dense/fused.ply.images.txt",
        report="results/{dataset}/dense/mvs.json",
    log:
        "logs/dense_mvs/{dataset}.log",
    benchmark:
        "benchmarks/dense_mvs/{dataset}.tsv"
    threads: threads_of("dense_mvs")
    resources:
        **resources_of("dense_mvs"),
    params:
        options=step_options("dense", "deterministic", keys={"dense": DENSE_MVS_KEYS}),
        # undistorted images and depth/normal maps, kept between runs so that a killed run
        # resumes; stamped with what they were made from and rebuilt when that changes
        workspace="results/{dataset}/dense/workspace",
    script:
        "../scripts/dense_mvs.py"


rule dense_map:
    input:
        unpack(map_input),
    output:
        map="results/{dataset}/dense/map.ply",
        report="results/{dataset}/dense/map.json",
    log:
        "logs/dense_map/{dataset}.log",
    benchmark:
        "benchmarks/dense_map/{dataset}.tsv"
    threads: threads_of("dense_map")
    resources:
        **resources_of("dense_map"),
    params:
        options=step_options("dense", keys={"dense": DENSE_MAP_KEYS}),
    script:
        "../scripts/dense_map.py"


# align.method scan: the reconstruction registered to the dataset's scan (no ground truth)
rule align_scan:
    input:
        model="results/{dataset}/sparse/model",
        fused="results/{dataset}/dense/fused.ply",
        scanner="results/{dataset}/dataset/scanner.ply",
        meta="results/{dataset}/dataset/dataset.json",
    output:
        aligned_model=directory("results/{dataset}/align/model"),
        aligned_fused="results/{dataset}/align/fused.ply",
        alignment="results/{dataset}/align/alignment.json",
    log:
        "logs/align_scan/{dataset}.log",
    benchmark:
        "benchmarks/align_scan/{dataset}.tsv"
    threads: threads_of("align_scan")
    resources:
        **resources_of("align_scan"),
    params:
        options=step_options("align", "deterministic", seed=True),
    script:
        "../scripts/align_scan.py"
