"""Adapter: rule localization_figure -> descloc.evaluation.query_figure.run_figure."""

from pathlib import Path

from descloc.evaluation.query_figure import run_figure
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="figure", dataset=snakemake.wildcards.dataset):
    inp = snakemake.input
    run_figure(
        cameras=Path(inp.cameras),
        meta=Path(inp.meta),
        images=Path(inp.images),
        model_dir=Path(inp.model),
        map_path=Path(inp.map),
        poses_csv=Path(inp.poses),
        inlier_files=[Path(p) for p in inp.inliers],
        errors_csv=Path(inp.errors),
        out=Path(snakemake.output.figure),
    )
