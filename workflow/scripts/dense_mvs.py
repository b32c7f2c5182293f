"""Adapter: rule dense_mvs -> descloc.mvs.dense.reconstruct_dense."""

from pathlib import Path

from descloc.datasets.base import read_split
from descloc.mvs.dense import dense_options, reconstruct_dense, write_report
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="dense_mvs", dataset=snakemake.wildcards.dataset):
    split = read_split(Path(snakemake.input.split))
    report = reconstruct_dense(
        model_dir=Path(snakemake.input.model),
        image_dir=Path(snakemake.input.images),
        train=set(split.loc[split.split == "train", "image"]),
        workspace=Path(snakemake.params.workspace),
        fused=Path(snakemake.output.fused),
        options=dense_options(snakemake.params.params, threads=snakemake.threads),
    )
    write_report(Path(snakemake.output.report), report)
