"""Adapter: rule baseline_index -> descloc.localization.sfm_baseline.BaselineIndex.build / save."""

from pathlib import Path

from descloc.datasets.base import read_split
from descloc.localization.localizers import baseline_options
from descloc.localization.sfm_baseline import BaselineIndex
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="baseline_index", dataset=snakemake.wildcards.dataset):
    split = read_split(Path(snakemake.input.split))
    BaselineIndex.build(
        Path(snakemake.input.model),
        Path(snakemake.input.database),
        set(split.loc[split.split == "train", "image"]),
        baseline_options(snakemake.params.params, threads=1, seed=snakemake.params.seed),
    ).save(Path(snakemake.output.index))
