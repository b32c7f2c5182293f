"""Figures: cumulative error curves and the top view are written (PNG) from small inputs,
unregistered queries included."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from descloc.geometry import Pose
from descloc.plots import plot_cumulative_errors, plot_top_view


def _is_png(path: Path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000


def test_cumulative_errors_and_top_view(tmp_path: Path) -> None:
    errors = pd.DataFrame(
        {
            "method": ["descriptor_matcher"] * 3 + ["sfm_baseline"] * 3,
            "image": ["a", "b", "c"] * 2,
            "registered": [True, True, False, True, True, True],
            "position_error": [0.05, 0.2, np.nan, 0.001, 0.002, 0.004],
            "rotation_error_deg": [0.3, 1.2, np.nan, 0.02, 0.03, 0.05],
        }
    )
    out = plot_cumulative_errors(errors, tmp_path / "plots" / "cumulative.png")
    assert _is_png(out)
    rng = np.random.default_rng(0)
    R = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # camera y (down) = world -z
    gt = {n: Pose.from_center(R, rng.normal(size=3) * 3) for n in ["t1", "t2", "a", "b", "c"]}
    est = {"descriptor_matcher": {"a": Pose.from_center(R, gt["a"].center + 0.3)}}
    top = plot_top_view(
        rng.normal(size=(5000, 3)), gt, est, tmp_path / "plots" / "top.png",
        train=["t1", "t2"], queries=["a", "b", "c"],
    )  # fmt: skip
    assert _is_png(top)
    assert not list((tmp_path / "plots").glob(".*.tmp"))  # written atomically
