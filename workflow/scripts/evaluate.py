"""Adapter: rule evaluate -> descloc.evaluation.metrics.run_evaluate."""

from pathlib import Path

from descloc.evaluation.metrics import run_evaluate
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="evaluate", dataset=snakemake.wildcards.dataset):
    run_evaluate(
        split=Path(snakemake.input.split),
        gt_poses=Path(snakemake.input.gt_poses),
        meta=Path(snakemake.input.meta),
        poses=dict(zip(snakemake.params.methods, map(Path, snakemake.input.poses), strict=True)),
        errors_out=Path(snakemake.output.errors),
        table_out=Path(snakemake.output.table),
        table_all_out=Path(snakemake.output.table_all),
    )
