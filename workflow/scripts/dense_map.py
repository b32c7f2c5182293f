"""Adapter: rule dense_map -> descloc.mvs.dense.build_map."""

from pathlib import Path

from descloc.datasets.base import read_split
from descloc.mvs.dense import build_map, map_options, scanner_cloud, write_report
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="dense_map", dataset=snakemake.wildcards.dataset):
    inp = snakemake.input
    if "vis" in inp.keys():  # the fused MVS cloud, without the points only queries made
        split = read_split(Path(inp.split))
        report = build_map(
            cloud_path=Path(inp.cloud),
            vis_path=Path(inp.vis),
            images_path=Path(inp.images),
            train=set(split.loc[split.split == "train", "image"]),
            out=Path(snakemake.output.map),
            options=map_options(snakemake.params.params),
        )
    else:  # the dataset's scanner cloud
        report = build_map(
            cloud_path=scanner_cloud(Path(inp.meta), Path(inp.scanner)),
            out=Path(snakemake.output.map),
            options=map_options(snakemake.params.params),
        )
    write_report(Path(snakemake.output.report), report)
