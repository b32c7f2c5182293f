"""Figures: the cumulative error curves and the top view draw exactly the errors and the
camera centres they are given (checked on the figures' artists), unregistered queries
included, and are written atomically as PNG."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from descloc.evaluation.error_plots import (
    COLOURS,
    cumulative_errors_figure,
    plot_cumulative_errors,
    plot_top_view,
    top_view_basis,
    top_view_figure,
)
from descloc.utils.geometry import Pose


def _is_png(path: Path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000


ERRORS = pd.DataFrame(
    {
        "method": ["descriptor_matcher"] * 3 + ["sfm_baseline"] * 3,
        "image": ["a", "b", "c"] * 2,
        "registered": [True, True, False, True, True, True],
        "position_error_m": [0.2, 0.05, np.nan, 0.001, 0.004, 0.002],
        "rotation_error_deg": [1.2, 0.3, np.nan, 0.02, 0.05, 0.03],
    }
)


def _curve(ax, label_start: str) -> tuple[np.ndarray, np.ndarray]:
    (line,) = [ln for ln in ax.get_lines() if ln.get_label().startswith(label_start)]
    return np.asarray(line.get_xdata()), np.asarray(line.get_ydata())


def test_cumulative_curves_are_the_sorted_errors_over_all_queries(tmp_path: Path) -> None:
    fig = cumulative_errors_figure(ERRORS, unit="m")
    pos_ax, rot_ax = fig.axes[:2]
    # descriptor_matcher: 2 of 3 registered -> the curve tops out at 2/3
    x, y = _curve(pos_ax, "descriptor_matcher (2/3)")
    np.testing.assert_allclose(x, [0, 0.05, 0.2])
    np.testing.assert_allclose(y, [0, 1 / 3, 2 / 3])
    x, y = _curve(rot_ax, "descriptor_matcher (2/3)")
    np.testing.assert_allclose(x, [0, 0.3, 1.2])
    x, y = _curve(pos_ax, "sfm_baseline (3/3)")
    np.testing.assert_allclose(x, [0, 0.001, 0.002, 0.004])
    np.testing.assert_allclose(y, [0, 1 / 3, 2 / 3, 1])
    assert pos_ax.get_xlabel() == "position error (m)"
    plt.close(fig)
    out = plot_cumulative_errors(ERRORS, tmp_path / "plots" / "cumulative.png", unit="m")
    assert _is_png(out)
    assert not list((tmp_path / "plots").glob(".*.tmp"))  # written atomically


def test_cumulative_curves_of_a_model_units_dataset_read_its_column() -> None:
    """errors.csv of a dataset in COLMAP's scale names its column in model units; the curve
    reads that column and the axis says the unit; the metric column name is refused."""
    errors = ERRORS.rename(columns={"position_error_m": "position_error_model_units"})
    fig = cumulative_errors_figure(errors, unit="model units")
    x, _ = _curve(fig.axes[0], "sfm_baseline (3/3)")
    np.testing.assert_allclose(x, [0, 0.001, 0.002, 0.004])
    assert fig.axes[0].get_xlabel() == "position error (model units)"
    plt.close(fig)
    with pytest.raises(KeyError, match="position_error_m"):
        cumulative_errors_figure(errors, unit="m")
    plt.close("all")


@pytest.fixture()
def scene() -> dict:
    rng = np.random.default_rng(0)
    # cameras looking horizontally in a world whose up axis is +y (not z): the top view must
    # find it from the cameras
    R = Rotation.from_euler("x", 180, degrees=True).as_matrix()  # camera y (down) = world -y
    names = ["t1", "t2", "a", "b", "c"]
    gt = {n: Pose.from_center(R, rng.normal(size=3) * 3) for n in names}
    est = {
        "descriptor_matcher": {"a": Pose.from_center(R, gt["a"].center + [0.3, 0.0, -0.2])},
        "sfm_baseline": {
            "a": Pose.from_center(R, gt["a"].center + 0.01),
            "b": Pose.from_center(R, gt["b"].center - 0.02),
        },
    }
    return {"gt": gt, "est": est, "map": rng.normal(size=(5000, 3))}


def test_top_view_draws_the_given_centres(scene: dict, tmp_path: Path) -> None:
    gt, est = scene["gt"], scene["est"]
    basis = top_view_basis(gt)
    np.testing.assert_allclose(np.abs(basis @ [0, 1.0, 0]), 0, atol=1e-12)  # up is not drawn
    fig = top_view_figure(scene["map"], gt, est, train=["t1", "t2"], queries=["a", "b", "c"])
    ax = fig.axes[0]
    by_label = {c.get_label(): np.asarray(c.get_offsets()) for c in ax.collections}
    np.testing.assert_allclose(
        by_label["query ground truth"], [gt[n].center @ basis.T for n in "abc"]
    )
    np.testing.assert_allclose(
        by_label["train cameras"], [gt[n].center @ basis.T for n in ("t1", "t2")]
    )
    for method, poses in est.items():
        np.testing.assert_allclose(
            by_label[method], [p.center @ basis.T for p in poses.values()], atol=1e-12
        )
        # each estimate joined to its own ground truth in the method's colour
        segments = [
            np.asarray(ln.get_xydata())
            for ln in ax.get_lines()
            if ln.get_color() == COLOURS[method]
        ]
        want = [np.stack([gt[n].center @ basis.T, p.center @ basis.T]) for n, p in poses.items()]
        assert len(segments) == len(want)
        for got, expected in zip(segments, want, strict=True):
            np.testing.assert_allclose(got, expected, atol=1e-12)
    assert len(by_label["map"]) == 5000
    plt.close(fig)
    top = plot_top_view(
        scene["map"], gt, est, tmp_path / "plots" / "top.png", train=["t1", "t2"],
        queries=["a", "b", "c"],
    )  # fmt: skip
    assert _is_png(top)
    assert not list((tmp_path / "plots").glob(".*.tmp"))
