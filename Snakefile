# Camera localization in dense point clouds by direct 2D-3D descriptor matching
# (Nadeem et al.). Stages, one rules file each, in DAG order:
# download -> ingest -> sparse -> dense -> features (3D keypoints, training pairs)
# -> matcher -> localize (Descriptor-Matcher and the SfM baseline) -> evaluate (tables).
from snakemake.utils import min_version

min_version("9.0")


configfile: "config/datasets.yaml"


include: "workflow/rules/common.smk"
include: "workflow/rules/download.smk"
include: "workflow/rules/ingest.smk"
include: "workflow/rules/sparse.smk"
include: "workflow/rules/dense.smk"
include: "workflow/rules/features.smk"
include: "workflow/rules/matcher.smk"
include: "workflow/rules/localize.smk"
include: "workflow/rules/evaluate.smk"


rule all:
    default_target: True
    input:
        expand("results/{dataset}/table.csv", dataset=TARGETS),
        expand("results/{dataset}/plots/top_view.png", dataset=TARGETS),
        expand("results/{dataset}/plots/localization.png", dataset=TARGETS),
        expand("results/{dataset}/plots/view.html", dataset=TARGETS),


rule all_datasets:
    input:
        expand("results/{dataset}/table.csv", dataset=DATASETS),
        expand("results/{dataset}/plots/top_view.png", dataset=DATASETS),
        expand("results/{dataset}/plots/localization.png", dataset=DATASETS),
        expand("results/{dataset}/plots/view.html", dataset=DATASETS),


rule all_tables:
    input:
        rules.paper_tables.output,


rule all_offline_tables:
    input:
        rules.offline_tables.output,


rule all_ingested:
    input:
        expand("results/{dataset}/dataset/dataset.json", dataset=DATASETS),
