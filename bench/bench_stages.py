"""Benchmark: wall time of each reconstruction stage on a dataset (default herzjesu25).

Runs ingest -> sparse -> dense_mvs -> dense_map through the package functions the workflow
calls, ``--repeats`` times each in a fresh temporary folder, and prints the median seconds per
stage with the spread. The baseline in the same run is the sparse stage with COLMAP's default
8192 features vs ``--baseline-features`` (fewer features), so the ratio is measured on the
same machine state. Not a test: these machines are shared and noisy.

    .venv/bin/python bench/bench_stages.py --dataset herzjesu25 --repeats 3
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import yaml

from descloc.config import load_config
from descloc.datasets.base import read_split
from descloc.ingest import ingest_dataset
from descloc.mvs.dense import build_map, dense_options, map_options, reconstruct_dense
from descloc.sfm.incremental import run_sparse, stage_options

REPO = Path(__file__).resolve().parents[1]


def timed(fn, *args, **kwargs) -> float:
    t0 = time.perf_counter()
    fn(*args, **kwargs)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", default="herzjesu25")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--baseline-features", type=int, default=2048)
    ap.add_argument(
        "--dense-repeats",
        type=int,
        default=None,
        help="repeat the dense stages only this many times (default: --repeats)",
    )
    args = ap.parse_args()

    with open(REPO / "config" / "datasets.yaml") as f:
        cfg = load_config(yaml.safe_load(f), base_dir=REPO)
    name = args.dataset
    entry, params = cfg.dataset(name), cfg.params(name)

    def inputs(ds: Path) -> dict[str, Path]:
        """The normalised dataset's files, as the sparse stage takes them."""
        names = {"split": "split.csv", "cameras": "cameras.csv", "gt_poses": "gt_poses.csv"}
        return {
            **{k: ds / v for k, v in names.items()},
            "meta": ds / "dataset.json",
            "images": ds / "images",
        }

    times: dict[str, list[float]] = {}
    for rep in range(args.repeats):
        with tempfile.TemporaryDirectory(prefix=f"bench_{name}_") as tmp:
            tmp = Path(tmp)
            ds = tmp / "dataset"
            times.setdefault("ingest", []).append(
                timed(
                    ingest_dataset,
                    name=name,
                    fmt=entry["format"],
                    root=cfg.dataset_root(name),
                    split=entry["split"],
                    seed=cfg.seed,
                    out_dir=ds,
                )
            )
            opts = stage_options(params, seed=cfg.seed, threads=args.threads)
            times.setdefault("sparse", []).append(
                timed(run_sparse, dataset=name, **inputs(ds), out_dir=tmp / "sparse", options=opts)
            )
            opts.sfm.max_num_features = args.baseline_features
            times.setdefault(f"sparse@{args.baseline_features}feat (baseline)", []).append(
                timed(
                    run_sparse, dataset=name, **inputs(ds), out_dir=tmp / "sparse_b", options=opts
                )
            )
            dense_repeats = args.repeats if args.dense_repeats is None else args.dense_repeats
            if rep >= dense_repeats:
                print(
                    f"repeat {rep + 1}/{args.repeats}: "
                    + ", ".join(
                        f"{k} {v[-1]:.1f} s" for k, v in times.items() if not k.startswith("dense")
                    ),
                    flush=True,
                )
                continue
            split = read_split(ds / "split.csv")
            train = set(split.loc[split.split == "train", "image"])
            times.setdefault("dense_mvs", []).append(
                timed(
                    reconstruct_dense,
                    model_dir=tmp / "sparse" / "model",
                    image_dir=ds / "images",
                    train=train,
                    workspace=tmp / "dense" / "workspace",
                    fused=tmp / "dense" / "fused.ply",
                    options=dense_options(params, threads=args.threads),
                )
            )
            times.setdefault("dense_map", []).append(
                timed(
                    build_map,
                    cloud_path=tmp / "dense" / "fused.ply",
                    vis_path=tmp / "dense" / "fused.ply.vis",
                    images_path=tmp / "dense" / "fused.ply.images.txt",
                    out=tmp / "dense" / "map.ply",
                    options=map_options(params),
                    train=train,
                )
            )
        print(
            f"repeat {rep + 1}/{args.repeats}: "
            + ", ".join(f"{k} {v[-1]:.1f} s" for k, v in times.items()),
            flush=True,
        )

    print(f"\n{name}: median seconds over {args.repeats} runs ({args.threads} threads)")
    for stage, values in times.items():
        print(
            f"  {stage:<32s} {statistics.median(values):8.1f}  "
            f"(min {min(values):.1f}, max {max(values):.1f})"
        )
    base = statistics.median(times[f"sparse@{args.baseline_features}feat (baseline)"])
    print(
        f"  ratio sparse(default) / sparse({args.baseline_features} features): "
        f"{statistics.median(times['sparse']) / base:.2f}"
    )


if __name__ == "__main__":
    main()
