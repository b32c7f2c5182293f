rule download:
    output:
        archive="resources/{dataset}/downloads/{filename}",
    log:
        "logs/download/{dataset}/{filename}.log",
    benchmark:
        "benchmarks/download/{dataset}/{filename}.tsv"
    retries: 1
    params:
        options=lambda wc: {
            "dataset": wc.dataset,
            "url": download_item(wc)["url"],
            "sha256": download_item(wc)["sha256"],
        },
    script:
        "../scripts/download.py"


rule extract:
    input:
        archives=downloads,
    output:
        extracted=directory("resources/{dataset}/extracted"),
    log:
        "logs/extract/{dataset}.log",
    benchmark:
        "benchmarks/extract/{dataset}.tsv"
    params:
        options=lambda wc: {
            "dataset": wc.dataset,
            "nested": CFG.dataset(wc.dataset)["source"]["nested"],
        },
    script:
        "../scripts/extract.py"
