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
