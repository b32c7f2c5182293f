# Camera localization in dense point clouds by direct 2D-3D descriptor matching
# (Nadeem et al.). Stages, one rules file each, in DAG order:
# download -> ingest -> sparse -> dense.
from snakemake.utils import min_version

min_version("9.0")


configfile: "config/datasets.yaml"


include: "workflow/rules/common.smk"
include: "workflow/rules/download.smk"
include: "workflow/rules/ingest.smk"
include: "workflow/rules/sparse.smk"
include: "workflow/rules/dense.smk"


rule all:
    default_target: True
    input:
        expand("results/{dataset}/dense/map.ply", dataset=TARGETS),


rule all_datasets:
    input:
        expand("results/{dataset}/dense/map.ply", dataset=DATASETS),


rule all_ingested:
    input:
        expand("results/{dataset}/dataset/dataset.json", dataset=DATASETS),
