"""Adapter: rule extract -> descloc.ingest.extract_downloads."""

from descloc.ingest import extract_downloads
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="extract", dataset=snakemake.wildcards.dataset):
    extract_downloads(
        list(snakemake.input),
        snakemake.output.extracted,
        nested=bool(snakemake.params.nested),
    )
