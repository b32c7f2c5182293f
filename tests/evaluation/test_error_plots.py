"""Figures: the cumulative error curves and the top view draw exactly the errors and the
camera centres they are given (checked on the figures' artists), unregistered queries
included, say what each mark is (labels, legend, units), and are written atomically as PNG;
the top view also without ground truth."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.collections import LineCollection
from scipy.spatial.transform import Rotation

from descloc.evaluation.error_plots import (
    GT_LABEL,
    cumulative_errors_figure,
    plot_cumulative_errors,
    plot_top_view,
    top_view_basis,
    top_view_figure,
)
from descloc.localization import methods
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
    x, y = _curve(pos_ax, "Descriptor-Matcher (2/3 registered)")
    np.testing.assert_allclose(x, [0, 0.05, 0.2])
    np.testing.assert_allclose(y, [0, 1 / 3, 2 / 3])
    x, y = _curve(rot_ax, "Descriptor-Matcher (2/3 registered)")
    np.testing.assert_allclose(x, [0, 0.3, 1.2])
    x, y = _curve(pos_ax, "SfM baseline (3/3 registered)")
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
    x, _ = _curve(fig.axes[0], "SfM baseline (3/3 registered)")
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


def _by_label(ax) -> dict:
    return {c.get_label(): c for c in ax.collections if not c.get_label().startswith("_")}


def _error_lines(ax) -> dict[str, np.ndarray]:
    """The error LineCollections of an axes by method (gid ``error:METHOD``)."""
    return {
        c.get_gid().split(":", 1)[1]: np.asarray(c.get_segments())
        for c in ax.collections
        if isinstance(c, LineCollection) and (c.get_gid() or "").startswith("error:")
    }


def test_top_view_draws_the_given_centres(scene: dict, tmp_path: Path) -> None:
    """Ground truth as open circles above everything, estimates as smaller filled markers of
    the method's shape, one error line per estimate, axes labelled with the unit, a legend
    naming every mark, and a zoom on the query with the largest error."""
    gt, est = scene["gt"], scene["est"]
    basis = top_view_basis(gt)
    np.testing.assert_allclose(np.abs(basis @ [0, 1.0, 0]), 0, atol=1e-12)  # up is not drawn
    fig = top_view_figure(
        scene["map"], gt, est, train=["t1", "t2"], queries=["a", "b", "c"], unit="m",
        dataset="scene x",
    )  # fmt: skip
    axes = {ax.get_label(): ax for ax in fig.axes}
    assert set(axes) == {"map", "zoom", "legend"}
    ax = axes["map"]
    by_label = _by_label(ax)
    truth = by_label[GT_LABEL]
    np.testing.assert_allclose(truth.get_offsets(), [gt[n].center @ basis.T for n in "abc"])
    assert len(truth.get_facecolors()) == 0 or (truth.get_facecolors()[:, 3] == 0).all()
    assert truth.get_zorder() > max(c.get_zorder() for c in ax.collections if c is not truth)
    np.testing.assert_allclose(
        by_label["train cameras"].get_offsets(), [gt[n].center @ basis.T for n in ("t1", "t2")]
    )
    lines = _error_lines(ax)
    assert set(lines) == set(est)
    for method, poses in est.items():
        marks = by_label[methods.label(method)]
        np.testing.assert_allclose(
            marks.get_offsets(), [p.center @ basis.T for p in poses.values()], atol=1e-12
        )
        assert marks.get_sizes().max() < truth.get_sizes().min()  # inside the open circle
        assert (marks.get_facecolors()[:, 3] == 1).all()  # filled
        # one line per registered estimate, from its own ground truth, in the method's colour
        want = [np.stack([gt[n].center @ basis.T, p.center @ basis.T]) for n, p in poses.items()]
        np.testing.assert_allclose(lines[method], want, atol=1e-12)
    shapes = {methods.style(m).marker for m in est}
    assert len(shapes) == len(est)  # a distinct marker per method
    assert len(by_label["map points"].get_offsets()) == 5000  # all of them: not subsampled
    assert "(m)" in ax.get_xlabel() and "(m)" in ax.get_ylabel()
    legend = [t.get_text() for t in axes["legend"].get_legend().get_texts()]
    assert legend == [
        "map points", "train cameras", "Descriptor-Matcher", "SfM baseline",
        GT_LABEL, "error: ground truth to estimate",
    ]  # fmt: skip
    assert "scene x" in fig._suptitle.get_text()
    # the zoom: query a (the Descriptor-Matcher's 0.36 off), positions from its ground truth
    zoom = axes["zoom"]
    assert "a" in zoom.get_title()
    np.testing.assert_allclose(_by_label(zoom)[GT_LABEL].get_offsets(), [[0, 0]], atol=1e-12)
    assert {m: len(s) for m, s in _error_lines(zoom).items()} == {m: 1 for m in est}
    assert "(m)" in zoom.get_xlabel()
    plt.close(fig)
    top = plot_top_view(
        scene["map"], gt, est, tmp_path / "plots" / "top.png", train=["t1", "t2"],
        queries=["a", "b", "c"],
    )  # fmt: skip
    assert _is_png(top)
    assert not list((tmp_path / "plots").glob(".*.tmp"))


def test_top_view_without_ground_truth(scene: dict, tmp_path: Path) -> None:
    """A dataset without ground truth: the map, the train cameras from the poses given and
    the estimates; no ground-truth artist, no error line, no zoom; the cameras' up axis still
    found (from the train cameras and the estimates)."""
    gt, est = scene["gt"], scene["est"]
    cams = {n: gt[n] for n in ("t1", "t2")}
    fig = top_view_figure(
        scene["map"], None, est, train=["t1", "t2"], train_poses=cams, unit="model units",
        max_points=1000,
    )  # fmt: skip
    axes = {ax.get_label(): ax for ax in fig.axes}
    assert set(axes) == {"map", "legend"}
    ax = axes["map"]
    basis = top_view_basis(gt)
    by_label = _by_label(ax)
    assert GT_LABEL not in by_label
    assert not any(isinstance(c, LineCollection) for a in fig.axes for c in a.collections)
    np.testing.assert_allclose(
        by_label["train cameras"].get_offsets(),
        [cams[n].center @ basis.T for n in ("t1", "t2")],
        atol=1e-12,
    )  # the cameras all look the same way: the same up axis as from the ground truth
    assert len(by_label[methods.label(methods.BASELINE)].get_offsets()) == 2
    assert len(by_label["map points (subsampled)"].get_offsets()) == 1000
    assert ax.get_xlabel().endswith("(model units)")
    legend = [t.get_text() for t in axes["legend"].get_legend().get_texts()]
    assert legend == [
        "map points (subsampled)", "train cameras", "Descriptor-Matcher", "SfM baseline"
    ]  # fmt: skip
    plt.close(fig)
    out = plot_top_view(scene["map"], None, est, tmp_path / "top.png", train=["t1", "t2"],
                        train_poses=cams)  # fmt: skip
    assert _is_png(out)
