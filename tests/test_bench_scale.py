"""bench/bench_scale.py's cost model: the power-law fit, the projection to other core counts,
and the fit of a runs table (rows as its ``collect`` writes them)."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

import pandas as pd
import pytest

REPO = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("bench_scale", REPO / "bench" / "bench_scale.py")
bench_scale = importlib.util.module_from_spec(spec)
sys.modules["bench_scale"] = bench_scale
spec.loader.exec_module(bench_scale)


def test_the_power_law_fit_recovers_its_exponent() -> None:
    import numpy as np

    x = np.array([45.0, 90.0, 180.0, 360.0])
    a, b = bench_scale.power_fit(x, 3.0 * x**1.5)
    assert a == pytest.approx(3.0) and b == pytest.approx(1.5)
    a, b = bench_scale.power_fit(x[:1], np.array([7.0]))  # one size: no exponent
    assert a == 7.0 and np.isnan(b)


def test_amdahl_projection_to_more_cores() -> None:
    # all parallel on 2 cores (cpu = 2 x wall): 16 cores take an eighth of the 2-core time
    assert bench_scale._on_cores(200.0, 100.0, 2, 16) == pytest.approx(200.0 / 16)
    # serial (cpu = wall): the same time on any number of cores
    assert bench_scale._on_cores(100.0, 100.0, 2, 16) == pytest.approx(100.0)
    assert bench_scale._on_cores(150.0, 100.0, 2, 2) == pytest.approx(100.0)


def test_the_fit_flags_a_superlinear_rule_and_projects(capsys) -> None:
    rows = []
    for n in (45, 90, 180):
        for rule, t in (("sparse", 2.0 * n**1.5), ("dense_mvs", 1.5 * n)):
            rows.append({"run": f"r{n}", "dataset": f"scale{n}", "photos": n, "width": 640,
                         "height": 480, "cores": 2, "rule": rule, "wall_s": t, "cpu_s": 2 * t,
                         "max_rss_mb": 10.0 * n, "map_points": 1000 * n, "keypoints3d": 20 * n,
                         "disk_mb": 5.0 * n, "job_wall_s": t})  # fmt: skip
    runs = pd.DataFrame(rows).reindex(columns=bench_scale.RUN_COLUMNS)
    args = argparse.Namespace(cores=2, width=640, height=480, project_cores=[2, 16],
                              at_resolution=None, leave_out=["synthesize_scene"])  # fmt: skip
    bench_scale.fit(runs, [360], args)
    out = capsys.readouterr().out
    sparse = next(line for line in out.splitlines() if line.startswith("sparse"))
    assert "1.50" in sparse and "faster than linear" in sparse
    dense = next(line for line in out.splitlines() if line.startswith("dense_mvs"))
    assert "1.00" in dense and "faster than linear" not in dense
    total = (2.0 * 360**1.5 + 1.5 * 360) / 60
    assert f"jobs summed {total:.0f} min" in out
    assert "peak memory 3.6 GB" in out and "disk 1.8 GB" in out
