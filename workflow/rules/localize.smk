rule baseline_index:
    input:
        model=model_input,
        database="results/{dataset}/sparse/database.db",
        split="results/{dataset}/dataset/split.csv",
    output:
        index="results/{dataset}/model/baseline_index.npz",
    log:
        "logs/baseline_index/{dataset}.log",
    benchmark:
        "benchmarks/baseline_index/{dataset}.tsv"
    threads: threads_of("baseline_index")
    resources:
        **resources_of("baseline_index"),
    params:
        options=step_options("localize", keys={"localize": ("baseline",)}, seed=True),
    script:
        "../scripts/baseline_index.py"


rule localize_chunk:
    input:
        unpack(localize_input),
    output:
        chunk="results/{dataset}/localize/{method}/chunks/{chunk}.csv",
        inliers="results/{dataset}/localize/{method}/chunks/{chunk}.inliers.npz",
        query_features="results/{dataset}/localize/{method}/chunks/{chunk}.features.npz",
    log:
        "logs/localize/{dataset}_{method}_{chunk}.log",
    benchmark:
        "benchmarks/localize_chunk/{dataset}_{method}_{chunk}.tsv"
    wildcard_constraints:
        method="|".join(LOCALIZERS),
    threads: threads_of("localize_chunk")
    resources:
        **resources_of("localize_chunk"),
    params:
        options=chunk_options,
    script:
        "../scripts/localize_chunk.py"


rule refine_chunk:
    input:
        unpack(localize_input),
    output:
        chunk="results/{dataset}/localize/{method}/chunks/{chunk}.csv",
        inliers="results/{dataset}/localize/{method}/chunks/{chunk}.inliers.npz",
    log:
        "logs/refine/{dataset}_{method}_{chunk}.log",
    benchmark:
        "benchmarks/refine_chunk/{dataset}_{method}_{chunk}.tsv"
    wildcard_constraints:
        method="|".join(REFINERS),
    threads: threads_of("refine_chunk")
    resources:
        **resources_of("refine_chunk"),
    params:
        options=chunk_options,
    script:
        "../scripts/refine_chunk.py"


rule localize:
    input:
        chunks=localize_chunks,
        meta="results/{dataset}/dataset/dataset.json",
    output:
        poses="results/{dataset}/localize/{method}/poses.csv",
        details="results/{dataset}/localize/{method}/details.csv",
    log:
        "logs/localize/{dataset}_{method}.log",
    benchmark:
        "benchmarks/localize/{dataset}_{method}.tsv"
    params:
        options=lambda wc: {"dataset": wc.dataset, "method": wc.method},
    script:
        "../scripts/localize.py"
