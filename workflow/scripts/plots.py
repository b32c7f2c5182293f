"""Adapter: rule plots -> descloc.evaluation.error_plots.run_plots."""

from pathlib import Path

from descloc.evaluation.error_plots import run_plots
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="plots", dataset=snakemake.wildcards.dataset):
    run_plots(
        split=Path(snakemake.input.split),
        gt_poses=Path(snakemake.input.gt_poses),
        meta=Path(snakemake.input.meta),
        errors_csv=Path(snakemake.input.errors),
        map_path=Path(snakemake.input.map),
        poses=dict(zip(snakemake.params.methods, map(Path, snakemake.input.poses), strict=True)),
        cumulative_out=Path(snakemake.output.cumulative),
        top_view_out=Path(snakemake.output.top_view),
    )
