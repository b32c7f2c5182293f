# Camera localization in dense point clouds by direct 2D-3D descriptor matching
# (Nadeem et al.). Stages, one rules file each (named as its rule, its step and its config
# section), in DAG order: download -> ingest -> sparse -> dense (-> align_scan where the
# model is registered to a scan) -> features3d -> train_pairs -> matcher (rule
# train_matcher) -> localize (the methods' chunks, their refinement) -> evaluate (tables).
from snakemake.utils import min_version

min_version("9.0")


configfile: "config/datasets.yaml"


include: "workflow/rules/common.smk"
include: "workflow/rules/download.smk"
include: "workflow/rules/ingest.smk"
include: "workflow/rules/sparse.smk"
include: "workflow/rules/dense.smk"
include: "workflow/rules/align_scan.smk"
include: "workflow/rules/features3d.smk"
include: "workflow/rules/train_pairs.smk"
include: "workflow/rules/matcher.smk"
include: "workflow/rules/localize.smk"
include: "workflow/rules/evaluate.smk"


# per dataset: table.csv and every figure; without ground truth, the poses and figures only
rule all:
    default_target: True
    input:
        lambda wc: dataset_targets(TARGETS),


rule all_datasets:
    input:
        lambda wc: dataset_targets(DATASETS),


rule all_tables:
    input:
        expand(
            "results/paper/table{n}.{ext}",
            n=[PAPER_DATASETS.index(d) + 1 for d in PAPER_SELECTED],
            ext=["csv", "md", "tex"],
        ),
        rules.paper_table8.output,


rule all_offline_tables:
    input:
        rules.offline_tables.output,


rule all_ingested:
    input:
        expand("results/{dataset}/dataset/dataset.json", dataset=DATASETS),
