"""Adapter: rule localize -> descloc.localization.localizers.merge_chunks."""

from pathlib import Path

from descloc.localization.localizers import merge_chunks
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

wc = snakemake.wildcards
with step_logging(snakemake.log[0], step=f"localize {wc.method}", dataset=wc.dataset):
    merge_chunks(
        [Path(p) for p in snakemake.input.chunks],
        Path(snakemake.output.poses),
        Path(snakemake.output.details),
    )
