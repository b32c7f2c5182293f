"""Rule ``dense_map``: the map the method localizes in, from the fused MVS cloud (its points
that train images made, outliers removed) or from the dataset's scanner cloud."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from descloc.data import images_in, read_split
from descloc.mvs.dense import write_report
from descloc.pointcloud.map_cloud import build_map, map_options, scanner_cloud
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def main(
    options: Mapping[str, Any],
    *,
    map: PathLike,  # noqa: A002  (the rule's output name)
    report: PathLike,
    cloud: PathLike | None = None,
    vis: PathLike | None = None,
    fused_images: PathLike | None = None,
    split: PathLike | None = None,
    meta: PathLike | None = None,
    scanner: PathLike | None = None,
    log: PathLike | None = None,
) -> dict[str, Any]:
    """``map`` (PLY) and ``report`` (map.json). ``options["dense"]["map_source"]`` says which
    inputs: ``mvs`` reads ``cloud`` (fused.ply), ``vis``, ``fused_images`` (fused.ply.images.txt)
    and ``split``; ``scanner`` reads ``meta`` (dataset.json, which must say the dataset has a
    scanner cloud) and ``scanner`` (scanner.ply)."""
    with job_logging(log, step="dense_map", dataset=options["dataset"]):
        source = options["dense"]["map_source"]
        opts = map_options(options)
        given = {"cloud": cloud, "vis": vis, "fused_images": fused_images, "split": split}
        given.update(meta=meta, scanner=scanner)
        needs = {"mvs": ("cloud", "vis", "fused_images", "split"), "scanner": ("meta", "scanner")}
        if source not in needs:
            raise ValueError(f"Unknown dense.map_source: {source!r} (one of {sorted(needs)})")
        missing = [k for k in needs[source] if given[k] is None]
        if missing:
            raise ValueError(f"dense_map from {source} needs {missing}")
        if source == "mvs":
            out = build_map(
                cloud_path=Path(cloud),  # type: ignore[arg-type]
                vis_path=Path(vis),  # type: ignore[arg-type]
                images_path=Path(fused_images),  # type: ignore[arg-type]
                train=set(images_in(read_split(split), "train")),  # type: ignore[arg-type]
                out=Path(map),
                options=opts,
            )
        else:
            out = build_map(
                cloud_path=scanner_cloud(Path(meta), Path(scanner)),  # type: ignore[arg-type]
                out=Path(map),
                options=opts,
            )
        write_report(Path(report), out)
    return out
