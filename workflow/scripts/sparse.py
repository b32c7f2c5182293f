"""Adapter: rule sparse -> descloc.sparse.run_sparse."""

from pathlib import Path

from descloc.logutil import step_logging
from descloc.sparse import run_sparse, stage_options

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="sparse", dataset=snakemake.wildcards.dataset):
    run_sparse(
        dataset=snakemake.wildcards.dataset,
        dataset_dir=Path(snakemake.input.split).parent,
        out_dir=Path(snakemake.output.alignment).parent,
        options=stage_options(
            snakemake.params.params, seed=snakemake.params.seed, threads=snakemake.threads
        ),
    )
