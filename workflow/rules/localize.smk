rule baseline_index:
    input:
        model="results/{dataset}/sparse/model",
        database="results/{dataset}/sparse/database.db",
        split="results/{dataset}/dataset/split.csv",
    output:
        index="results/{dataset}/model/baseline_index.npz",
    log:
        "logs/baseline_index/{dataset}.log",
    params:
        params=stage_params("localize", keys={"localize": ("baseline",)}),
        seed=CFG.seed,
    script:
        "../scripts/baseline_index.py"


rule localize_chunk:
    input:
        unpack(localize_input),
    output:
        chunk="results/{dataset}/localize/{method}/chunks/{chunk}.csv",
        inliers="results/{dataset}/localize/{method}/chunks/{chunk}.inliers.npz",
    log:
        "logs/localize/{dataset}_{method}_{chunk}.log",
    benchmark:
        "benchmarks/localize/{dataset}_{method}_{chunk}.tsv"
    threads: 2
    resources:
        mem_mb=6000,
    params:
        params=lambda wc: localize_params(CFG.params(wc.dataset), wc.method),
        chunks=lambda wc: CFG.params(wc.dataset)["localize"]["chunks"],
        seed=CFG.seed,
    script:
        "../scripts/localize_chunk.py"


rule localize:
    input:
        chunks=localize_chunks,
    output:
        poses="results/{dataset}/localize/{method}/poses.csv",
        details="results/{dataset}/localize/{method}/details.csv",
    log:
        "logs/localize/{dataset}_{method}.log",
    script:
        "../scripts/localize_merge.py"
