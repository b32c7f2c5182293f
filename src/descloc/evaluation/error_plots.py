"""Figures of a dataset's evaluation: cumulative error curves of every method, and a top view
of the map with the ground-truth and estimated camera centres joined by lines."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from descloc.evaluation.metrics import position_error_column
from descloc.localization.results import is_registered
from descloc.utils.geometry import Pose
from descloc.utils.io import atomic_path

COLOURS = {
    "descriptor_matcher": "tab:red",
    "descriptor_matcher_refined": "tab:green",
    "sfm_baseline": "tab:blue",
}


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight")
    return Path(path)


def plot_cumulative_errors(errors: pd.DataFrame, out: Path, *, unit: str) -> Path:
    """Share of ALL queries localized within a position / rotation error (an unregistered
    query never counts, so a curve tops out at the registered share), saved as PNG;
    ``errors`` is errors.csv of a dataset in ``unit``."""
    plt = _figure()
    fig = cumulative_errors_figure(errors, unit=unit)
    path = _save(fig, out)
    plt.close(fig)
    return path


def cumulative_errors_figure(errors: pd.DataFrame, *, unit: str):
    """The figure of :func:`plot_cumulative_errors`: per method, one step curve per axis
    (position, in ``unit``; rotation) labelled with the method and its registered/queries
    count."""
    plt = _figure()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    columns = (position_error_column(unit), "rotation_error_deg")
    for method, e in errors.groupby("method", sort=False):
        n = len(e)
        reg = e[e.registered.astype(bool)]
        for ax, col in zip(axes, columns, strict=True):
            v = np.sort(reg[col].to_numpy(dtype=float))
            y = np.arange(1, v.size + 1) / max(n, 1)
            ax.step(np.r_[0, v], np.r_[0, y], where="post", label=f"{method} ({len(reg)}/{n})",
                    color=COLOURS.get(str(method)))  # fmt: skip
    for ax, label in zip(axes, (f"position error ({unit})", "rotation error (deg)"), strict=True):
        ax.set_xscale("symlog", linthresh=1e-3 if "deg" not in label else 1e-2)
        ax.set_xlabel(label)
        ax.set_ylabel("share of queries")
        ax.set_ylim(0, 1.02)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    fig.suptitle("Cumulative localization errors")
    return fig


def _up_axis(poses: list[Pose]) -> np.ndarray:
    """The world's up direction as the cameras see it: minus their mean image-down axis."""
    down = np.mean([p.R.T @ np.array([0.0, 1.0, 0.0]) for p in poses], axis=0)
    n = np.linalg.norm(down)
    return -down / n if n > 0 else np.array([0.0, 0.0, 1.0])


def _plane_basis(up: np.ndarray) -> np.ndarray:
    a = np.array([1.0, 0, 0]) if abs(up[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(up, a)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(up, e1)])


def plot_top_view(
    map_points: np.ndarray,
    gt: Mapping[str, Pose],
    estimates: Mapping[str, Mapping[str, Pose]],
    out: Path,
    *,
    train: list[str] | None = None,
    queries: list[str] | None = None,
) -> Path:
    """:func:`top_view_figure` saved as PNG."""
    plt = _figure()
    fig = top_view_figure(map_points, gt, estimates, train=train, queries=queries)
    path = _save(fig, out)
    plt.close(fig)
    return path


def top_view_basis(gt: Mapping[str, Pose]) -> np.ndarray:
    """(2, 3): the top view's axes, perpendicular to the cameras' up direction."""
    return _plane_basis(_up_axis(list(gt.values())))


def top_view_figure(
    map_points: np.ndarray,
    gt: Mapping[str, Pose],
    estimates: Mapping[str, Mapping[str, Pose]],
    *,
    train: list[str] | None = None,
    queries: list[str] | None = None,
    max_points: int = 60_000,
    seed: int = 0,
):
    """The map seen from above (:func:`top_view_basis`), train centres (green), ground-truth
    query centres (black), estimated centres per method (labelled with the method), each
    joined to its ground truth by a line of the method's colour."""
    plt = _figure()
    basis = top_view_basis(gt)
    rng = np.random.default_rng(seed)
    pts = np.asarray(map_points)
    if len(pts) > max_points:
        pts = pts[rng.choice(len(pts), max_points, replace=False)]
    xy = pts @ basis.T
    fig, ax = plt.subplots(figsize=(8, 8))
    ax.scatter(xy[:, 0], xy[:, 1], s=0.2, c="0.7", linewidths=0, label="map", rasterized=True)
    if train:
        c = np.array([gt[n].center for n in train if n in gt]) @ basis.T
        ax.scatter(c[:, 0], c[:, 1], s=6, c="tab:green", marker="^", label="train cameras")
    q_names = [n for n in (queries if queries is not None else gt) if n in gt]
    q_names = [n for n in q_names if n not in set(train or [])]
    g = np.array([gt[n].center for n in q_names]) @ basis.T if q_names else np.zeros((0, 2))
    ax.scatter(g[:, 0], g[:, 1], s=18, c="k", label="query ground truth")
    for method, est in estimates.items():
        colour = COLOURS.get(method)
        e = [(gt[n].center @ basis.T, p.center @ basis.T) for n, p in est.items() if n in gt]
        if not e:
            continue
        for a, b in e:
            ax.plot([a[0], b[0]], [a[1], b[1]], color=colour, lw=0.8)
        b = np.array([b for _, b in e])
        ax.scatter(b[:, 0], b[:, 1], s=12, color=colour, marker="x", label=f"{method}")
    ax.set_aspect("equal")
    ax.legend(loc="best", fontsize=8, markerscale=2)
    ax.set_title("Top view: map, ground-truth and estimated query centres")
    return fig


def registered_poses(poses_csv: Path) -> dict[str, Pose]:
    """The registered rows of a poses.csv as Poses."""
    df = pd.read_csv(poses_csv)
    out = {}
    for r in df.itertuples(index=False):
        if is_registered(r.registered):
            out[r.image] = Pose.from_quat_t([r.qw, r.qx, r.qy, r.qz], [r.tx, r.ty, r.tz])
    return out


__all__ = [
    "cumulative_errors_figure",
    "plot_cumulative_errors",
    "plot_top_view",
    "registered_poses",
    "top_view_basis",
    "top_view_figure",
]
