rule evaluate:
    input:
        poses=expand("results/{{dataset}}/localize/{method}/poses.csv", method=METHODS),
        split="results/{dataset}/dataset/split.csv",
        meta="results/{dataset}/dataset/dataset.json",
    output:
        errors="results/{dataset}/errors.csv",
        table="results/{dataset}/table.csv",
        table_all="results/{dataset}/table_all.csv",
    log:
        "logs/evaluate/{dataset}.log",
    params:
        methods=METHODS,
    script:
        "../scripts/evaluate.py"
