"""Benchmark: the sparse stage (rule sparse's step) on an ingested dataset with its image
pairs chosen two ways, interleaved ``--repeats`` times: wall time, the pairs COLMAP matched,
registered images, and the aligned model's camera errors against the ground truth (train and
query centre medians), with the ratio of median times.

    .venv/bin/python bench/bench_sparse_pairs.py --results results/synthetic --repeats 1 \\
        --baseline matcher=exhaustive --candidate matcher=retrieval retrieval_neighbours=20

``--results`` is a run's ``results/<dataset>`` (its ``dataset/`` is read, nothing is
written there). Other ``sparse`` settings come from the configuration (config/datasets.yaml
and the dataset's overrides). Not a test: these machines are shared and noisy.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import zlib  # noqa: F401  (before pycolmap: see descloc/__init__.py)
from pathlib import Path

import pycolmap
import yaml

from descloc.config import load_config
from descloc.paths import DatasetPaths
from descloc.steps import sparse

REPO = Path(__file__).resolve().parents[1]


def settings(pairs: list[str]) -> dict:
    return {k: yaml.safe_load(v) for k, v in (p.split("=", 1) for p in pairs)}


def run(options: dict, d: DatasetPaths, out: Path) -> dict:
    """Rule sparse's step on the ingested dataset ``d`` into ``out``."""
    inputs = {k: getattr(d, k) for k in ("split", "cameras", "gt_poses", "meta", "images")}
    made = {"model": "model", "database": "database.db", "unregistered": "unregistered.txt",
            "alignment": "alignment.json"}  # fmt: skip
    outputs = {k: out / f for k, f in made.items()}
    t0 = time.perf_counter()
    report = sparse.main(options, **inputs, **outputs, threads=2)
    seconds = time.perf_counter() - t0
    db = pycolmap.Database.open(out / "database.db")
    try:
        matched = db.num_matched_image_pairs()
    finally:
        db.close()
    return {"seconds": seconds, "pairs": matched, "registered": report["registered"],
            "train_m": report["train"]["position_median"],
            "query_m": report["query"]["position_median"]}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--results", type=Path, required=True)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--baseline", nargs="*", default=["matcher=exhaustive"])
    ap.add_argument("--candidate", nargs="*", default=["matcher=retrieval"])
    args = ap.parse_args()
    name = args.results.name
    d = DatasetPaths(name, base=args.results.parent.parent)
    cfg = load_config(yaml.safe_load((REPO / "config/datasets.yaml").read_text()), base_dir=REPO)
    params = cfg.params(name)
    variants = {"baseline": settings(args.baseline), "candidate": settings(args.candidate)}
    rows: dict[str, list[dict]] = {k: [] for k in variants}
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.repeats):
            for label, values in variants.items():
                options = {"dataset": name, "seed": cfg.seed, **params,
                           "sparse": {**params["sparse"], **values}}  # fmt: skip
                r = run(options, d, Path(tmp) / f"{label}{rep}" / "sparse")
                rows[label].append(r)
                print(f"repeat {rep + 1} {label} {values}: {r['seconds']:.1f} s, {r['pairs']} "
                      f"pairs, {r['registered']} registered, centre medians train "
                      f"{r['train_m']:.4g} m, query {r['query_m']:.4g} m", flush=True)  # fmt: skip
    med = {k: statistics.median(r["seconds"] for r in v) for k, v in rows.items()}
    print(f"median seconds: {med}; candidate / baseline {med['candidate'] / med['baseline']:.3f}")


if __name__ == "__main__":
    main()
