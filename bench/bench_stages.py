"""Benchmark: wall time of each reconstruction stage on a dataset (default herzjesu25).

Runs ingest -> sparse -> dense_mvs -> dense_map through the steps the workflow's rules call
(``descloc.steps.<rule>.main``), ``--repeats`` times each in a fresh temporary folder, and
prints the median seconds per stage with the spread. The baseline in the same run is the
sparse stage with COLMAP's default 8192 features vs ``--baseline-features`` (fewer features),
so the ratio is measured on the same machine state. Not a test: these machines are shared and noisy.

    .venv/bin/python bench/bench_stages.py --dataset herzjesu25 --repeats 3
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

import yaml
from _timing import print_repeat, timed

from descloc.config import load_config
from descloc.paths import DatasetPaths
from descloc.steps import dense_map, dense_mvs, ingest, sparse

REPO = Path(__file__).resolve().parents[1]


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

    def options(**sections) -> dict:
        """The options the workflow gives a step: this dataset's parameters and the seed."""
        return {"dataset": name, "seed": cfg.seed, **params, **sections}

    times: dict[str, list[float]] = {}
    for rep in range(args.repeats):
        with tempfile.TemporaryDirectory(prefix=f"bench_{name}_") as tmp:
            d = DatasetPaths(name, base=Path(tmp))  # the workflow's layout, in tmp
            ingested = {k: getattr(d, k) for k in ("split", "cameras", "gt_poses", "meta")}
            ingested["images"] = d.images
            times.setdefault("ingest", []).append(
                timed(
                    ingest.main,
                    {
                        "dataset": name,
                        "seed": cfg.seed,
                        "format": entry["format"],
                        "split": entry["split"],
                        "scanner": entry.get("scanner"),
                        "link_images": True,
                    },
                    source=cfg.dataset_root(name),
                    root=cfg.dataset_root(name),
                    scanner=d.scanner,
                    **ingested,
                )
            )
            for label, out, features in (
                ("sparse", d.results / "sparse", params["sparse"]["max_num_features"]),
                (
                    f"sparse@{args.baseline_features}feat (baseline)",
                    d.results / "sparse_b",
                    args.baseline_features,
                ),
            ):
                sp = {**params["sparse"], "max_num_features": features}
                times.setdefault(label, []).append(
                    timed(
                        sparse.main,
                        options(sparse=sp),
                        **ingested,
                        model=out / "model",
                        database=out / "database.db",
                        unregistered=out / "unregistered.txt",
                        alignment=out / "alignment.json",
                        threads=args.threads,
                    )
                )
            dense_repeats = args.repeats if args.dense_repeats is None else args.dense_repeats
            if rep >= dense_repeats:
                print_repeat(rep, args.repeats, times, skip="dense")
                continue
            fused = {"fused": d.fused, "vis": d.fused_vis, "fused_images": d.fused_images}
            times.setdefault("dense_mvs", []).append(
                timed(
                    dense_mvs.main,
                    options(),
                    model=d.model,
                    split=d.split,
                    images=d.images,
                    workspace=d.workspace,
                    **fused,
                    report=d.mvs_report,
                    threads=args.threads,
                )
            )
            times.setdefault("dense_map", []).append(
                timed(
                    dense_map.main,
                    options(dense={**params["dense"], "map_source": "mvs"}),
                    cloud=fused["fused"],
                    vis=fused["vis"],
                    fused_images=fused["fused_images"],
                    split=d.split,
                    map=d.map,
                    report=d.map_report,
                )
            )
        print_repeat(rep, args.repeats, times)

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
