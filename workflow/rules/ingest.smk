rule synthesize_scene:
    output:
        "results/{dataset}/scene/scene.json",
    log:
        "logs/synthesize_scene/{dataset}.log",
    benchmark:
        "benchmarks/synthesize_scene/{dataset}.tsv"
    threads: 2
    resources:
        mem_mb=4000,
    params:
        options=lambda wc: CFG.params(wc.dataset)["synthetic"],
        seed=CFG.seed,
    script:
        "../scripts/synthesize_scene.py"


rule ingest:
    input:
        unpack(ingest_input),
    output:
        split="results/{dataset}/dataset/split.csv",
        meta="results/{dataset}/dataset/dataset.json",
    log:
        "logs/ingest/{dataset}.log",
    params:
        root=dataset_root,
        fmt=lambda wc: CFG.dataset(wc.dataset)["format"],
        split=lambda wc: CFG.dataset(wc.dataset)["split"],
        link=lambda wc: CFG.params(wc.dataset)["ingest"]["link_images"],
        scanner=lambda wc: CFG.dataset(wc.dataset).get("scanner"),
        seed=CFG.seed,
    script:
        "../scripts/ingest.py"
