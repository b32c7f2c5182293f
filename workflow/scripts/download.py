"""Adapter: rule download -> descloc.datasets.fetch.download."""

from pathlib import Path

from descloc.datasets.fetch import download
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="download", dataset=snakemake.wildcards.dataset):
    download(snakemake.params.url, Path(snakemake.output[0]), sha256=snakemake.params.sha256)
