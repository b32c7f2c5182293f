"""Benchmark: the cost model. The headline job (``results/<dataset>/table.csv``) on the synthetic
street at several sizes, with each rule's wall time, CPU time and peak memory from Snakemake's
benchmark files, fitted per rule as ``time = a * photos ** b`` (and peak memory likewise), and
the fit's projection to other sizes.

    .venv/bin/python bench/bench_scale.py run --sizes 45 90 180      # runs, appended to --runs
    .venv/bin/python bench/bench_scale.py fit                        # fit and project
    .venv/bin/python bench/bench_scale.py fit --predict 334 1077 --cores 16

A size is the photo count: 80 % train and 20 % query (the default scene's 72 + 18), on
``max(1, round(photos / 90))`` blocks of street (``synthetic.blocks``), so that the map and the
street grow with the photos as the paper's scenes do; ``--width``/``--height`` (default the
default scene's 640x480) and ``--focal`` set the camera. Each run is a fresh scratch working
directory (nothing of this checkout's ``results/`` is read) with ``--cores`` (default 2); one
row per (run, rule) is appended to ``--runs`` (CSV) as soon as the run ends, so a killed
benchmark keeps what it measured. The baseline in the same benchmark is the smallest size:
each rule's time is also given as a ratio to it. The exponent ``b`` says how a rule grows:
1 is linear in the photos; fitted also against map points and 3D keypoints. Not a test:
these machines are shared and noisy; say what else was running beside the numbers.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pandas as pd
import PIL.Image
import yaml

from descloc.localization import methods

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = Path(sys.executable).parent / "snakemake"
PHOTOS_PER_BLOCK = 90  # the default scene's 72 + 18 on its one block
RUN_COLUMNS = ["run", "dataset", "photos", "train", "query", "blocks", "width", "height",
               "cores", "rule", "jobs", "wall_s", "cpu_s", "max_rss_mb", "map_points",
               "keypoints3d", "disk_mb", "job_wall_s", "shortlist_length", "shortlist_recall",
               "observation_recall", "shortlist_top1", "forest_precision", "dm_registered",
               "dm_median_m", "refined_median_m", "baseline_median_m", "date"]  # fmt: skip


def scene_of(photos: int) -> dict:
    """The synthetic settings of a size: 80 % train, 20 % query, one block per 90 photos."""
    query = max(1, round(photos * 0.2))
    return {"n_train": photos - query, "n_query": query,
            "blocks": max(1, round(photos / PHOTOS_PER_BLOCK))}  # fmt: skip


def config_of(name: str, photos: int, width: int, height: int, focal: float) -> dict:
    synthetic = {**scene_of(photos), "width": width, "height": height, "focal": focal}
    return {
        "targets": [name],
        "datasets": {
            name: {
                "format": "synthetic",
                "description": f"The synthetic street at {photos} photos (bench_scale)",
                "source": {"generate": True},
                "split": {"method": "official"},
                # as config/datasets.yaml's synthetic entry
                "overrides": {"synthetic": synthetic, "localize": {"sift_first_octave": 0}},
            }
        },
    }


def _du_mb(path: Path) -> float:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) / 1e6


def run_once(work: Path, photos: int, args: argparse.Namespace) -> list[dict]:
    """One headline job at ``photos`` photos in ``work``; one row per rule."""
    name = f"scale{photos}"
    work.mkdir(parents=True, exist_ok=True)
    cfg = work / "scale.yaml"
    cfg.write_text(yaml.safe_dump(config_of(name, photos, args.width, args.height, args.focal)))
    cmd = [str(SNAKEMAKE), "--snakefile", str(REPO / "Snakefile"), "--directory", str(work),
           "--configfile", str(REPO / "config/datasets.yaml"), str(cfg),
           "--cores", str(args.cores), "--rerun-incomplete",
           "--", f"results/{name}/table.csv"]  # fmt: skip
    env = {**os.environ, "PATH": f"{SNAKEMAKE.parent}:{os.environ.get('PATH', '')}"}
    t0 = time.perf_counter()
    with (work / "bench_scale.log").open("w") as out:
        proc = subprocess.run(cmd, stdout=out, stderr=subprocess.STDOUT, env=env, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(
            f"bench_scale: the run at {photos} photos failed; see {work}/bench_scale.log"
        )
    return collect(work, name, args.cores, wall)


def _median(table: pd.DataFrame, method: str, error: str = "position") -> float:
    row = table[(table["method"] == method) & (table["error"] == error)]
    return float(row["median"].iloc[0]) if len(row) else math.nan


def collect(work: Path, name: str, cores: int, wall: float) -> list[dict]:
    """The rows of a finished run of dataset ``name`` in working directory ``work``: per rule,
    the sum of its jobs' wall and CPU seconds and the largest peak resident memory; per run,
    the sizes (photos, map points, 3D keypoints, disk), the shortlist's recall, the forest's
    precision and each method's registered share and median error."""
    rules: dict[str, dict] = defaultdict(lambda: {"jobs": 0, "wall_s": 0.0, "cpu_s": 0.0,
                                                  "max_rss_mb": 0.0})  # fmt: skip
    for tsv in sorted((work / "benchmarks").glob("**/*.tsv")):
        rel = tsv.relative_to(work / "benchmarks")
        stem = rel.name.removesuffix(".tsv")
        mine = (len(rel.parts) > 2 and rel.parts[1] == name) or stem == name  # download/NAME/..
        if not (mine or stem.startswith(f"{name}_") or rel.parts[0].startswith("paper_table")):
            continue
        with tsv.open() as f:
            row = list(csv.DictReader(f, delimiter="\t"))[-1]
        r = rules[tsv.relative_to(work / "benchmarks").parts[0]]
        r["jobs"] += 1
        r["wall_s"] += float(row["s"])
        r["cpu_s"] += float(row.get("cpu_time") or "nan")
        rss = row.get("max_rss") or "nan"
        r["max_rss_mb"] = max(r["max_rss_mb"], float(rss if rss != "NA" else "nan"))
    res = work / "results" / name
    meta = json.loads((res / "dataset/dataset.json").read_text())
    cameras = pd.read_csv(res / "dataset/cameras.csv")
    if len(cameras):
        size = int(cameras["width"].iloc[0]), int(cameras["height"].iloc[0])
    else:  # no intrinsics given: the first photo's size
        size = PIL.Image.open(
            next(p for p in (res / "dataset/images").rglob("*") if p.is_file())
        ).size
    keypoints = None
    for report in sorted((res / "features3d").glob("*.json")):
        keypoints = json.loads(report.read_text()).get("keypoints", keypoints)
    val = json.loads((res / "model/validation.json").read_text())
    shortlist = val["shortlist"]
    obs = shortlist.get("observations") or {}
    table = pd.read_csv(res / "table_all.csv")
    (work / "table_all.csv").write_text(table.to_csv(index=False))  # kept beside the log
    dm = table[(table["method"] == methods.PAPER) & (table["error"] == "position")]
    scene = res / "scene/scene.json"
    counts = meta.get("counts", {})
    common = {
        "run": work.name, "dataset": name,
        "photos": int(counts["train"]) + int(counts["query"]),
        "train": counts["train"], "query": counts["query"],
        "blocks": json.loads(scene.read_text())["options"].get("blocks", 1)
        if scene.is_file() else None,
        "width": size[0], "height": size[1], "cores": cores,
        "map_points": json.loads((res / "dense/map.json").read_text()).get("points"),
        "keypoints3d": keypoints,
        "disk_mb": round(_du_mb(work / "results"), 1), "job_wall_s": round(wall, 1),
        "shortlist_length": shortlist.get("length"),
        "shortlist_recall": shortlist["recall"].get(str(shortlist.get("length"))),
        # with shortlist observations: the recall from the other photos at its length
        "observation_recall": obs.get("recall_other_photos", {}).get(str(obs.get("length"))),
        "shortlist_top1": val["validation"].get("shortlist_top1"),
        "forest_precision": val["validation"].get("precision"),
        "dm_registered": float(dm["registered"].iloc[0] / dm["queries"].iloc[0]),
        "dm_median_m": _median(table, methods.PAPER),
        "refined_median_m": _median(table, methods.REFINED),
        "baseline_median_m": _median(table, methods.BASELINE),
        "date": time.strftime("%Y-%m-%d"),
    }  # fmt: skip
    return [{**common, "rule": k, **v} for k, v in sorted(rules.items())]


def append_rows(path: Path, rows: list[dict]) -> None:
    new = not path.is_file()
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=RUN_COLUMNS)
        if new:
            w.writeheader()
        for row in rows:
            w.writerow({k: row.get(k) for k in RUN_COLUMNS})


def power_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(a, b) of y = a * x ** b, least squares in log-log; b is nan with fewer than 2 sizes."""
    ok = (x > 0) & (y > 0) & np.isfinite(y)
    if len(np.unique(x[ok])) < 2:
        return float(np.median(y[ok])) if ok.any() else math.nan, math.nan
    b, loga = np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)
    return float(math.exp(loga)), float(b)


def _on_cores(cpu: float, wall: float, fit_cores: int, cores: int) -> float:
    """A rule's wall time on ``cores`` from its CPU and wall time on ``fit_cores`` (Amdahl:
    the parallel share p that explains cpu / wall, then cpu * ((1 - p) + p / cores))."""
    speedup = min(max(cpu / wall, 1.0), float(fit_cores)) if wall > 0 else 1.0
    p = 0.0 if fit_cores == 1 else (1 - 1 / speedup) * fit_cores / (fit_cores - 1)
    return cpu * ((1 - p) + p / cores)


def fit(runs: pd.DataFrame, predict: list[int], args: argparse.Namespace) -> None:
    """Fit the synthetic street's runs (datasets ``scale*``) at ``--cores`` and ``--width`` x
    ``--height``, per rule, and project the headline job to the ``predict`` sizes."""
    family = runs["dataset"].str.startswith("scale") & (runs["cores"] == args.cores)
    same = (runs["width"] == args.width) & (runs["height"] == args.height)
    # a run at another resolution (the street, or its export through a paper entry, such as
    # the Shop-Facade-sized run): per-rule factors against the fit at its photo count
    other = runs[(runs["cores"] == args.cores) & ~same]
    runs = runs[family & same]
    if runs.empty:
        raise SystemExit(f"bench_scale: no runs of the synthetic street at {args.cores} cores")
    sizes = sorted(runs["photos"].unique())
    print(f"{runs['run'].nunique()} runs at {sizes} photos, {args.width}x{args.height}, "
          f"{args.cores} cores; fits y = a * x^b")  # fmt: skip
    per_run = runs.groupby("run").first().sort_values("photos")
    x = per_run["photos"].to_numpy(float)
    for col in ("map_points", "keypoints3d", "disk_mb", "job_wall_s"):
        _, b = power_fit(x, per_run[col].to_numpy(float))
        print(f"  {col:<17} ~ photos^{b:.2f}  ({', '.join(map(str, per_run[col]))})")
    for col in ("shortlist_recall", "observation_recall", "shortlist_top1", "forest_precision",
                "dm_registered",
                "dm_median_m", "refined_median_m", "baseline_median_m"):  # fmt: skip
        print(f"  {col:<17} {', '.join(f'{v:.3g}' for v in per_run[col])}")
    print(f"\n{'rule':<18} {'b: photos':>9} {'map pts':>8} {'kp3d':>6} {'memory':>7}  "
          f"wall s at {', '.join(map(str, sizes))}")  # fmt: skip
    models = {}
    for rule, g in runs.groupby("rule"):
        g = g.sort_values("photos")
        gx = g["photos"].to_numpy(float)
        wall, cpu, rss = (g[c].to_numpy(float) for c in ("wall_s", "cpu_s", "max_rss_mb"))
        fits = {"wall": power_fit(gx, wall), "cpu": power_fit(gx, cpu),
                "rss": power_fit(gx, rss)}  # fmt: skip
        models[rule] = fits
        bm = power_fit(g["map_points"].to_numpy(float), wall)[1]
        bk = power_fit(g["keypoints3d"].to_numpy(float), wall)[1]
        flag = "  <- faster than linear" if fits["wall"][1] > 1.15 else ""
        print(f"{rule:<18} {fits['wall'][1]:>9.2f} {bm:>8.2f} {bk:>6.2f} {fits['rss'][1]:>7.2f}  "
              f"{', '.join(f'{t:.0f}' for t in wall)}{flag}")  # fmt: skip

    def at(f: tuple[float, float], n: int) -> float:
        a, b = f
        return a if math.isnan(b) else a * n**b

    # a run at another resolution scales each rule's projection by its ratio to the fit at
    # that run's photo count (time and memory of the per-pixel stages grow with the pixels)
    factor: dict[str, dict[str, float]] = {r: {"wall": 1.0, "cpu": 1.0, "rss": 1.0} for r in models}
    if args.at_resolution:
        w, h = args.at_resolution
        ref = other[(other["width"] == w) & (other["height"] == h)]
        if ref.empty:
            raise SystemExit(f"bench_scale: no run at {w}x{h} to scale the projection by")
        print(f"\nat {w}x{h}: per-rule factors from the run(s) at {sorted(ref['photos'].unique())}"
              " photos")  # fmt: skip
        for rule, m in models.items():
            g = ref[ref["rule"] == rule]
            for key, col in (("wall", "wall_s"), ("cpu", "cpu_s"), ("rss", "max_rss_mb")):
                if len(g):
                    factor[rule][key] = float(
                        np.median(
                            [v / at(m[key], n) for v, n in zip(g[col], g["photos"], strict=True)]
                        )
                    )
            print(
                f"  {rule:<18} time x{factor[rule]['wall']:.2f}, memory x{factor[rule]['rss']:.2f}"
            )

    models = {r: m for r, m in models.items() if r not in args.leave_out}
    disk_fit = power_fit(x, per_run["disk_mb"].to_numpy(float))
    for n in predict:
        parts = {r: at(m["wall"], n) * factor[r]["wall"] for r, m in models.items()}
        line = ", ".join(
            f"{r} {t / 60:.0f}" for r, t in sorted(parts.items(), key=lambda i: -i[1])[:5]
        )
        peak = max(at(m["rss"], n) * factor[r]["rss"] for r, m in models.items())
        on = {c: sum(_on_cores(at(m["cpu"], n) * factor[r]["cpu"], parts[r], args.cores, c)
                     for r, m in models.items()) for c in args.project_cores}  # fmt: skip
        cores = ", ".join(f"{t / 60:.0f} min on {c} cores" for c, t in on.items())
        disk = at(disk_fit, n) / 1000
        print(f"\nprojected at {n} photos: jobs summed {sum(parts.values()) / 60:.0f} min "
              f"({line} min), {cores}; largest job peak memory {peak / 1000:.1f} GB; "
              f"disk {disk:.1f} GB")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("mode", choices=["run", "fit", "collect"])
    ap.add_argument("--work", type=Path, help="collect: a finished run's working directory")
    ap.add_argument("--dataset", help="collect: the dataset it ran")
    ap.add_argument("--wall", type=float, default=math.nan, help="collect: its wall seconds")
    ap.add_argument("--sizes", type=int, nargs="+", default=[45, 90, 180])
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--focal", type=float, default=525.0)
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--runs", type=Path, default=REPO / "docs/bench_scale_runs.csv",
                    help="the CSV that runs append to and fits read")  # fmt: skip
    ap.add_argument("--predict", type=int, nargs="*", default=[334, 1077])
    ap.add_argument("--project-cores", type=int, nargs="*", default=[2, 16])
    ap.add_argument(
        "--at-resolution",
        type=int,
        nargs=2,
        metavar=("W", "H"),
        help="project at this resolution (needs a run of the street at it)",
    )
    ap.add_argument(
        "--leave-out",
        nargs="*",
        default=["synthesize_scene"],
        help="rules left out of the projection (a real dataset renders nothing)",
    )
    ap.add_argument("--keep", action="store_true", help="keep the scratch directories")
    args = ap.parse_args()
    if args.mode == "run":
        scratch = Path(tempfile.mkdtemp(prefix="bench_scale-"))
        for photos in args.sizes:
            work = scratch / f"{time.strftime('%Y%m%dT%H%M%S')}-{photos}"
            rows = run_once(work, photos, args)
            append_rows(args.runs, rows)
            print(f"{photos} photos: {rows[0]['job_wall_s'] / 60:.1f} min, "
                  f"map {rows[0]['map_points']} points", flush=True)  # fmt: skip
            if not args.keep:
                shutil.rmtree(work / "results", ignore_errors=True)
        print(f"runs in {args.runs}; scratch {scratch}")
    if args.mode == "collect":
        append_rows(args.runs, collect(args.work, args.dataset, args.cores, args.wall))
    fit(pd.read_csv(args.runs), args.predict, args)


if __name__ == "__main__":
    main()
