"""Report the reconstruction stage's results for datasets the workflow has built: registered
images, aligned camera centres against ground truth, map size, and for synthetic scenes the
map's accuracy and completeness against ``scanner.ply``.

    .venv/bin/python bench/check_reconstruction.py synthetic herzjesu25 templering
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from descloc.data import images_in, read_split
from descloc.pointcloud.formats import read_point_cloud

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the test scenes
from fixtures.mvs_scene import cloud_metrics, visible_scanner_mask  # noqa: E402


def report(results: Path, name: str) -> None:
    base = results / name
    print(f"== {name}")
    if (base / "sparse" / "alignment.json").is_file():
        sparse_report(base)
    map_report(base)


def sparse_report(base: Path) -> None:
    align = json.loads((base / "sparse" / "alignment.json").read_text())
    unreg = (base / "sparse" / "unregistered.txt").read_text().split()
    print(
        f"  registered {align['registered']}/{align['images']} "
        f"(train {align['train_registered']}, query {align['query_registered']}); "
        f"unregistered: {unreg or 'none'}"
    )
    if align["aligned"]:
        for split in ("train", "query"):
            s = align[split]
            if s.get("count"):
                print(
                    f"  {split} centres vs ground truth: median {s['position_median']:.4g}, "
                    f"max {s['position_max']:.4g}; rotation median "
                    f"{s['rotation_median_deg']:.3f} deg ({s['count']} images)"
                )
        everything = [r["position_error"] for r in align["per_image"]]
        print(
            f"  all aligned centres: median {np.median(everything):.4g}; "
            f"scale {align['scale']:.6g}, {align['inliers']}/{align['train_centres_used']} "
            "train inliers"
        )


def map_report(base: Path) -> None:
    map_json = base / "dense" / "map.json"
    if not map_json.is_file():
        return
    m = json.loads(map_json.read_text())
    print(
        f"  map.ply: {m['points']} points (from {m['input_points']}; query-only removed "
        f"{m.get('query_only_removed', 0)}, SOR removed {m['sor_removed']}); median spacing "
        f"{m['median_spacing']:.4g}"
    )
    mvs_json = base / "dense" / "mvs.json"
    if mvs_json.is_file():
        mvs = json.loads(mvs_json.read_text())
        print(
            f"  MVS: {mvs['backend']} backend, {mvs['mode']} mode, seconds "
            + ", ".join(f"{k} {v:.1f}" for k, v in mvs["seconds"].items())
        )
    scene = base / "scene"
    if (scene / "scanner.ply").is_file():
        split = read_split(base / "dataset" / "split.csv")
        train = images_in(split, "train")
        ref = read_point_cloud(scene / "scanner.ply").points
        dense = read_point_cloud(base / "dense" / "map.ply").points
        mask = visible_scanner_mask(scene, train, ref)
        cm = cloud_metrics(dense, ref, radius=0.10, reference_mask=mask)
        print(
            f"  vs scanner.ply: median distance {cm.median_distance:.4f} m, p90 "
            f"{cm.p90_distance:.4f} m; coverage of the {int(mask.sum())} scanner points "
            f"visible from train cameras within 10 cm: {100 * cm.coverage:.1f}%"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("datasets", nargs="+")
    ap.add_argument("--results", type=Path, default=Path("results"))
    args = ap.parse_args()
    for name in args.datasets:
        report(args.results, name)


if __name__ == "__main__":
    main()
