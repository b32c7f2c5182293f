"""Adapter: rule dense_map -> descloc.dense.build_map."""

from pathlib import Path

from descloc.datasets.base import read_split
from descloc.dense import build_map, map_options, scanner_cloud, write_report
from descloc.logutil import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="dense_map", dataset=snakemake.wildcards.dataset):
    split = read_split(Path(snakemake.input.split).parent)
    from_mvs = "vis" in snakemake.input.keys()
    if from_mvs:
        cloud = Path(snakemake.input.cloud)
    else:
        cloud = scanner_cloud(Path(snakemake.input.meta))
    report = build_map(
        cloud_path=cloud,
        out=Path(snakemake.output.map),
        options=map_options(snakemake.params.params),
        train=set(split.loc[split.split == "train", "image"]) if from_mvs else None,
    )
    write_report(Path(snakemake.output.report), report)
