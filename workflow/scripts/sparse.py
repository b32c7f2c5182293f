"""Adapter: rule sparse -> descloc.sfm.incremental.run_sparse."""

from pathlib import Path

from descloc.sfm.incremental import run_sparse, stage_options
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="sparse", dataset=snakemake.wildcards.dataset):
    inp = snakemake.input
    run_sparse(
        dataset=snakemake.wildcards.dataset,
        split=Path(inp.split),
        cameras=Path(inp.cameras),
        gt_poses=Path(inp.gt_poses),
        meta=Path(inp.meta),
        images=Path(inp.images),
        out_dir=Path(snakemake.output.alignment).parent,
        options=stage_options(
            snakemake.params.params, seed=snakemake.params.seed, threads=snakemake.threads
        ),
    )
