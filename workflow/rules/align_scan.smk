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
