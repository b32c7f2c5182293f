"""Adapter: rules paper_tables / offline_tables -> descloc.evaluation.paper_report.write_*_tables."""

from pathlib import Path

from descloc.evaluation.paper_report import write_offline_tables, write_paper_tables
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step=snakemake.rule, dataset="paper"):
    ours = dict(zip(snakemake.params.datasets, map(Path, snakemake.input.tables), strict=True))
    out_dir = Path(snakemake.output[0]).parent
    if snakemake.rule == "paper_tables":
        write_paper_tables(ours, out_dir)
    else:
        write_offline_tables(ours, out_dir)
