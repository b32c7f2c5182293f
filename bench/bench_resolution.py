"""Benchmark: the dense map's resolution as a trade-off. For each ``dense.max_image_size``, the
workflow from the dense stage on (dense_mvs, dense_map, features3d, the matcher, localization,
evaluation) of one dataset, and per size: the dense stage's time (stereo, fusion), the map's
point count and median point spacing, the Descriptor-Matcher's median position / rotation
error, P90 and registered queries, and the SfM baseline's median for reference.

    .venv/bin/python bench/bench_resolution.py --dataset herzjesu25 --sizes 1200 1600 2400

The dataset's ingestion and sparse model are computed once (in this checkout's ``results/``,
by Snakemake, as ``snakemake results/{dataset}/sparse/model`` would) and copied, with their
times, into a scratch directory per size, so every size starts from the same SfM model and
only what depends on the dense map runs again. Each run is one Snakemake call with
``--cores`` (default 2) and a configfile that sets only that dataset's
``overrides.dense.max_image_size``. Not a test: these machines are shared and noisy; say what
else was running beside the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import yaml

from descloc.evaluation.metrics import nearest_rank, position_error_column, position_error_unit
from descloc.localization import methods

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = Path(sys.executable).parent / "snakemake"


def snakemake(work: Path, configfiles: list[Path], targets: list[str], cores: int, log: Path):
    cmd = [str(SNAKEMAKE), "--snakefile", str(REPO / "Snakefile"), "--directory", str(work),
           "--configfile", str(REPO / "config/datasets.yaml"), *map(str, configfiles),
           "--cores", str(cores), "--rerun-incomplete", "--", *targets]  # fmt: skip
    env = {**os.environ, "PATH": f"{SNAKEMAKE.parent}:{os.environ.get('PATH', '')}"}
    with log.open("a") as out:
        proc = subprocess.run(cmd, stdout=out, stderr=subprocess.STDOUT, env=env, check=False)
    if proc.returncode != 0:
        raise SystemExit(f"bench_resolution: {' '.join(cmd)} failed; see {log}")


def measure(work: Path, dataset: str) -> dict:
    res = work / "results" / dataset
    mvs = json.loads((res / "dense/mvs.json").read_text())
    dmap = json.loads((res / "dense/map.json").read_text())
    err = pd.read_csv(res / "errors.csv")
    unit = position_error_unit(err.columns)
    if unit != "m":  # the keys below say metres
        raise SystemExit(f"bench_resolution: {dataset} is in {unit}, not metres")
    column = position_error_column(unit)
    out = {
        "max_image_size": mvs["max_image_size"],
        "stereo_s": mvs["seconds"].get("stereo", float("nan")),
        "fusion_s": mvs["seconds"].get("fusion", float("nan")),
        "map_points": dmap["points"],
        "spacing_m": dmap["median_spacing"],
    }
    for method, tag in ((methods.PAPER, "dm"), (methods.BASELINE, "baseline")):
        e = err[err.method == method]
        reg = e[e.registered.astype(bool)]
        out[f"{tag}_median_m"] = float(reg[column].median())
        out[f"{tag}_median_deg"] = float(reg.rotation_error_deg.median())
        if tag == "dm":
            out["dm_p90_m"] = nearest_rank(reg[column].to_numpy(), 90)
            out["dm_registered"] = f"{len(reg)}/{len(e)}"
    out["dm_median_over_spacing"] = out["dm_median_m"] / out["spacing_m"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--dataset", default="herzjesu25")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1200, 1600, 2400])
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--keep", action="store_true", help="keep the scratch directories")
    args = ap.parse_args()
    ds = args.dataset
    scratch = Path(tempfile.mkdtemp(prefix="bench_resolution-"))
    log = scratch / "snakemake.log"
    # the shared start: ingestion and SfM, in this checkout (reused if up to date)
    snakemake(REPO, [], [f"results/{ds}/sparse/model"], args.cores, log)
    rows = []
    for size in args.sizes:
        work = scratch / f"size-{size}"
        for part in ("dataset", "sparse"):
            shutil.copytree(REPO / "results" / ds / part, work / "results" / ds / part,
                            symlinks=True, copy_function=shutil.copy2)  # fmt: skip
        cfg = work / "resolution.yaml"
        cfg.write_text(yaml.safe_dump(
            {"datasets": {ds: {"overrides": {"dense": {"max_image_size": size}}}}}
        ))  # fmt: skip
        t0 = time.perf_counter()
        snakemake(work, [cfg], [f"results/{ds}/errors.csv"], args.cores, log)
        row = {**measure(work, ds), "from_dense_min": (time.perf_counter() - t0) / 60}
        rows.append(row)
        print(json.dumps(row), flush=True)
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    table = pd.DataFrame(rows)
    print(f"\n{ds}, dense.max_image_size sweep ({args.cores} cores):")
    print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    print(f"log: {log}")


if __name__ == "__main__":
    main()
