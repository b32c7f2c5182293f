"""Adapter: rule ingest -> descloc.ingest.ingest_dataset."""

from pathlib import Path

from descloc.ingest import ingest_dataset
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="ingest", dataset=snakemake.wildcards.dataset):
    ingest_dataset(
        name=snakemake.wildcards.dataset,
        fmt=snakemake.params.fmt,
        root=snakemake.params.root,
        split=snakemake.params.split,
        seed=snakemake.params.seed,
        out_dir=Path(snakemake.output.meta).parent,
        link_images=snakemake.params.link,
        scanner=snakemake.params.scanner,
    )
