"""Adapter: rules paper_tables / offline_tables -> descloc.paper.write_*_tables."""

from pathlib import Path

from descloc.logutil import step_logging
from descloc.paper import write_offline_tables, write_paper_tables

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step=snakemake.rule, dataset="paper"):
    ours = dict(zip(snakemake.params.datasets, map(Path, snakemake.input.tables), strict=True))
    out_dir = Path(snakemake.output[0]).parent
    if snakemake.rule == "paper_tables":
        write_paper_tables(ours, out_dir)
    else:
        write_offline_tables(ours, out_dir)
