rule download:
    output:
        "resources/{dataset}/downloads/{filename}",
    log:
        "logs/download/{dataset}/{filename}.log",
    retries: 1
    params:
        url=lambda wc: download_item(wc)["url"],
        sha256=lambda wc: download_item(wc)["sha256"],
    script:
        "../scripts/download.py"


rule extract:
    input:
        lambda wc: [
            f"resources/{wc.dataset}/downloads/{item['filename']}"
            for item in CFG.downloads(wc.dataset)
        ],
    output:
        extracted=directory("resources/{dataset}/extracted"),
    log:
        "logs/extract/{dataset}.log",
    params:
        nested=lambda wc: CFG.dataset(wc.dataset)["source"]["nested"],
    script:
        "../scripts/extract.py"
