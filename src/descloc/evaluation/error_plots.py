"""Figures of a dataset's evaluation: cumulative error curves of every method, and a top view
of the map with the ground-truth and estimated camera centres joined by lines."""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from descloc.evaluation.metrics import position_error_column
from descloc.localization import methods
from descloc.localization.results import is_registered, read_local_poses
from descloc.utils.geometry import Pose
from descloc.utils.io import atomic_path

# each method's colour and top-view marker are its registry entry's (methods.Style): the
# shipped ones' markers each smaller than the one drawn before it, all smaller than the open
# ground-truth circle, so that estimates at one place stay visible
GT_SIZE = 110
GT_LABEL = "ground truth (query)"
TRAIN_LABEL = "train cameras"
MAP_LABEL = "map points"
ERROR_LABEL = "error: ground truth to estimate"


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
    (position, in ``unit``; rotation) labelled with the method's name and its
    registered/queries count."""
    plt = _figure()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    columns = (position_error_column(unit), "rotation_error_deg")
    for method, e in errors.groupby("method", sort=False):
        n = len(e)
        reg = e[e.registered.astype(bool)]
        for ax, col in zip(axes, columns, strict=True):
            v = np.sort(reg[col].to_numpy(dtype=float))
            y = np.arange(1, v.size + 1) / max(n, 1)
            label = f"{methods.label(str(method))} ({len(reg)}/{n} registered)"
            ax.step(np.r_[0, v], np.r_[0, y], where="post", label=label,
                    color=methods.style(str(method)).colour)  # fmt: skip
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
    """The world's up direction as the cameras see it: minus their mean image-down axis
    (+z where there are no cameras)."""
    if not poses:
        return np.array([0.0, 0.0, 1.0])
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
    gt: Mapping[str, Pose] | None,
    estimates: Mapping[str, Mapping[str, Pose]],
    out: Path,
    **kwargs: Any,
) -> Path:
    """:func:`top_view_figure` (same arguments, ``gt`` None for a dataset without ground
    truth) saved as PNG."""
    plt = _figure()
    fig = top_view_figure(map_points, gt, estimates, **kwargs)
    path = _save(fig, out)
    plt.close(fig)
    return path


def top_view_basis(poses: Mapping[str, Pose]) -> np.ndarray:
    """(2, 3): the top view's axes, perpendicular to the up direction of the cameras
    ``poses`` (the ground truth where there is one)."""
    return _plane_basis(_up_axis(list(poses.values())))


def _centres(poses: Mapping[str, Pose], names: Iterable[str], basis: np.ndarray) -> np.ndarray:
    """(N, 2) top-view positions of the camera centres of ``names`` found in ``poses``."""
    c = [poses[n].center for n in names if n in poses]
    return np.array(c).reshape(-1, 3) @ basis.T


def _draw_estimates(
    ax, gt, estimates, basis, *, names=None, origin: float | np.ndarray = 0.0
) -> None:
    """Each method's estimated centres (filled, the method's marker, smaller than the
    ground-truth ring and drawn on top of the methods before it) and, with ``gt``, a
    LineCollection per method from each ground truth to its estimate (gid ``error:METHOD``).
    ``names``: only these queries; ``origin`` is subtracted from every position."""
    from matplotlib.collections import LineCollection

    for k, (method, est) in enumerate(estimates.items()):
        look = methods.style(method)
        colour, marker, size = look.colour, look.marker, look.size
        shown = [n for n in est if names is None or n in names]
        if gt is not None:
            pairs = [n for n in shown if n in gt]
            segments = np.stack(
                [_centres(gt, pairs, basis), _centres(est, pairs, basis)], axis=1
            ).reshape(-1, 2, 2)
            lines = LineCollection(segments - origin, colors=colour, linewidths=0.8,
                                   zorder=3, gid=f"error:{method}")  # fmt: skip
            ax.add_collection(lines)
        c = _centres(est, shown, basis) - origin
        ax.scatter(c[:, 0], c[:, 1], s=size, color=colour, marker=marker, linewidths=0,
                   zorder=4 + k, label=methods.label(method))  # fmt: skip


def _draw_ground_truth(
    ax, gt, names, basis, *, origin: float | np.ndarray = 0.0, size: float = GT_SIZE
) -> None:
    """The ground-truth centres of ``names``: open black circles above every other artist."""
    g = _centres(gt, names, basis) - origin
    ax.scatter(g[:, 0], g[:, 1], s=size, facecolors="none", edgecolors="k",
               linewidths=1.0, zorder=20, label=GT_LABEL)  # fmt: skip


def _gap(a: Pose, b: Pose, basis: np.ndarray) -> float:
    """The distance between two camera centres in the top view (horizontal)."""
    return float(np.linalg.norm((b.center - a.center) @ basis.T))


def _zoom_query(gt, estimates, names, basis) -> str | None:
    """The query whose estimate lies farthest from its ground truth in the top view (over
    every method), the one the zoom panel shows; None where no query has both."""
    best, far = None, -1.0
    for est in estimates.values():
        for n in names:
            if n in est:
                d = _gap(gt[n], est[n], basis)
                if d > far:
                    best, far = n, d
    return best


def top_view_figure(
    map_points: np.ndarray,
    gt: Mapping[str, Pose] | None,
    estimates: Mapping[str, Mapping[str, Pose]],
    *,
    train: list[str] | None = None,
    queries: list[str] | None = None,
    train_poses: Mapping[str, Pose] | None = None,
    unit: str = "model units",
    dataset: str | None = None,
    max_points: int = 60_000,
    seed: int = 0,
):
    """The map seen from above (:func:`top_view_basis`) with the camera centres.

    Axes ``fig.axes``: the map (``"map"``), with ground truth a zoom on one query
    (``"zoom"``, :func:`_zoom_query`, positions relative to its ground truth), and the legend
    (``"legend"``); each is found by its label (``ax.get_label()``).

    Drawn: the map points (grey, at most ``max_points`` of them, "map points (subsampled)"
    where that drops some), the ``train`` cameras (purple triangles) from ``train_poses``
    (default: ``gt``), each method's estimated centres of ``estimates`` (filled markers of the
    method's colour and shape, labelled with its registry entry's label) and, where
    ``gt`` is given, the ground-truth query centres as open black circles drawn on top of
    everything, with a thin line of the method's colour from each ground truth to each
    estimate (the error in the top view). ``gt`` None (a dataset without ground truth): no
    ground truth, no error lines and no zoom. ``queries``: the query names (default: every
    ``gt`` name not in ``train``); ``unit`` labels the axes; ``dataset`` names the title.

    Long: one figure drawn layer by layer on the same axes (map, train cameras, each
    method's estimates with their error lines, legend and frame); the layers share the axes,
    the colours and the frame.
    """
    plt = _figure()
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    train = list(train or [])
    cams = train_poses if train_poses is not None else (gt or {})
    if gt is not None:
        q_names = [n for n in (queries if queries is not None else gt) if n in gt]
        q_names = [n for n in q_names if n not in set(train)]
        basis = top_view_basis(gt)
    else:
        q_names = []
        seen = {n: cams[n] for n in train if n in cams}
        seen.update({f"{m}/{n}": p for m, est in estimates.items() for n, p in est.items()})
        basis = top_view_basis(seen)
    zoom = _zoom_query(gt, estimates, q_names, basis) if gt is not None else None
    layout = [["map", "zoom"], ["map", "legend"]] if zoom else [["map", "legend"]]
    fig, axd = plt.subplot_mosaic(layout, figsize=(13, 8), width_ratios=[2.2, 1])
    ax = axd["map"]
    for label, a in axd.items():
        a.set_label(label)

    rng = np.random.default_rng(seed)
    pts = np.asarray(map_points).reshape(-1, 3)
    subsampled = len(pts) > max_points
    if subsampled:
        pts = pts[rng.choice(len(pts), max_points, replace=False)]
    xy = pts @ basis.T
    ax.scatter(xy[:, 0], xy[:, 1], s=0.2, c="0.7", linewidths=0, rasterized=True, zorder=1,
               label=MAP_LABEL + (" (subsampled)" if subsampled else ""))  # fmt: skip
    t = _centres(cams, train, basis)
    if len(t):
        ax.scatter(t[:, 0], t[:, 1], s=14, c="tab:purple", marker="^", linewidths=0, zorder=2,
                   label=TRAIN_LABEL)  # fmt: skip
    _draw_estimates(ax, gt, estimates, basis)
    if gt is not None:
        _draw_ground_truth(ax, gt, q_names, basis)
    ax.set_aspect("equal")
    ax.set_xlabel(f"horizontal axis 1 ({unit})")
    ax.set_ylabel(f"horizontal axis 2 ({unit})")
    ax.grid(True, alpha=0.2)
    ax.set_title("seen from above, perpendicular to the cameras' mean up direction", fontsize=9)

    if zoom:
        z = axd["zoom"]
        origin = _centres(gt, [zoom], basis)[0]
        _draw_estimates(z, gt, estimates, basis, names={zoom}, origin=origin)
        _draw_ground_truth(z, gt, [zoom], basis, origin=origin, size=GT_SIZE / 2)
        z.autoscale_view()
        half = max(np.abs(np.r_[z.get_xlim(), z.get_ylim()]).max() * 1.3, 1e-9)
        z.set_xlim(-half, half)
        z.set_ylim(-half, half)
        z.set_aspect("equal")
        z.set_xlabel(f"axis 1, from the ground truth ({unit})", fontsize=8)
        z.set_ylabel(f"axis 2, from the ground truth ({unit})", fontsize=8)
        z.tick_params(labelsize=7)
        z.xaxis.set_major_locator(MaxNLocator(5))
        z.yaxis.set_major_locator(MaxNLocator(5))
        gap = [
            f"{methods.label(m)}: {_gap(gt[zoom], est[zoom], basis):.2g} {unit}"
            for m, est in estimates.items()
            if zoom in est
        ]
        z.text(0.03, 0.97, "horizontal distance to the ground truth\n" + "\n".join(gap),
               transform=z.transAxes, va="top", fontsize=7,
               bbox={"facecolor": "white", "alpha": 0.8, "lw": 0})  # fmt: skip
        z.grid(True, alpha=0.3)
        z.set_title(f"zoom on {zoom}\n(the query with the largest error)", fontsize=9)
        ax.annotate(zoom, origin, xytext=(8, -14), textcoords="offset points", fontsize=7)

    handles, labels = ax.get_legend_handles_labels()
    if gt is not None and estimates:
        handles.append(Line2D([], [], color="0.3", lw=0.8))
        labels.append(ERROR_LABEL)
    lax = axd["legend"]
    lax.set_axis_off()
    note = (
        None if gt is not None else "no ground truth for this dataset:\nestimates only, no errors"
    )
    legend = lax.legend(handles, labels, loc="upper left" if zoom else "center left",
                        fontsize=9, frameon=False, title=note, title_fontsize=9,
                        alignment="left")  # fmt: skip
    for h, label in zip(legend.legend_handles, labels, strict=True):
        if hasattr(h, "set_sizes"):  # the scatters' legend markers at a readable size
            h.set_sizes([GT_SIZE if label == GT_LABEL else 30])
    fig.suptitle(f"Top view{f' of {dataset}' if dataset else ''}: map, cameras and estimates")
    return fig


def registered_poses(poses_csv: Path, frame_offset: Any) -> dict[str, Pose]:
    """The registered rows of a poses.csv (the user's frame) as Poses of the local frame
    (the dataset's ``frame_offset`` taken off: the map's and the ground truth's frame)."""
    df = read_local_poses(Path(poses_csv), frame_offset)
    out = {}
    for r in df.itertuples(index=False):
        if is_registered(r.registered):
            out[r.image] = Pose.from_quat_t([r.qw, r.qx, r.qy, r.qz], [r.tx, r.ty, r.tz])
    return out


def registered_by_method(
    methods: Sequence[str], poses: Sequence[str | os.PathLike[str]], frame_offset: Any
) -> dict[str, dict[str, Pose]]:
    """:func:`registered_poses` of each method of ``methods``, from its poses.csv (``poses``,
    in the same order)."""
    return {m: registered_poses(Path(p), frame_offset) for m, p in zip(methods, poses, strict=True)}


def sfm_poses(model: Path) -> dict[str, Pose]:
    """The registered images of a COLMAP model folder as ``{name: Pose}`` (cam_from_world in
    the model's frame): the train cameras of a dataset without ground truth."""
    import pycolmap

    out = {}
    for im in pycolmap.Reconstruction(str(model)).images.values():
        if im.has_pose:
            T = im.cam_from_world()
            out[im.name] = Pose(np.asarray(T.rotation.matrix()), np.asarray(T.translation))
    return out


__all__ = [
    "cumulative_errors_figure",
    "plot_cumulative_errors",
    "plot_top_view",
    "registered_poses",
    "sfm_poses",
    "top_view_basis",
    "top_view_figure",
]
