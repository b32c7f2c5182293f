"""Adapter: rule download -> descloc.download.download."""

from pathlib import Path

from descloc.download import download
from descloc.logutil import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="download", dataset=snakemake.wildcards.dataset):
    download(snakemake.params.url, Path(snakemake.output[0]), sha256=snakemake.params.sha256)
