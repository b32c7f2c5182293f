"""A self-contained 3D view of a dataset as one HTML file (plotly, plotly.js embedded, so that
it opens offline): the dense map (subsampled, in its colours), the train cameras, and every
query's ground-truth camera and estimated camera per method, drawn as camera frusta
(wireframe pyramids), one legend entry per group.

Poses are world-to-camera (docs/conventions.md): a frustum's apex is the camera centre
``c = -R^T t`` and its base is the image rectangle at depth ``scale`` along the optical axis
``R^T [0, 0, 1]``.

The page is machine-checkable: every trace carries ``meta = {"group": ..., "cameras": N,
"images": [...]}`` (the map's: ``{"group": "map", "points": n, "of": N}``); a JSON element
(``SUMMARY_ID``) holds what was drawn; a script at the top of the body records JavaScript
errors (``window.onerror``, unhandled rejections, ``console.error``) into ``ERRORS_ID``; and
once plotly has drawn the figure a script writes what the rendered graph holds
(``gd._fullData``) and whether its WebGL scene exists into ``RENDERED_ID``.
"""

from __future__ import annotations

import html
import json
import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from descloc.data import Camera
from descloc.evaluation.metrics import pose_errors
from descloc.localization import methods
from descloc.pointcloud.filters import median_spacing
from descloc.utils.frame import as_float32_local
from descloc.utils.geometry import Pose
from descloc.utils.io import atomic_path

if TYPE_CHECKING:
    import plotly.graph_objects as go
    import pycolmap

logger = logging.getLogger(__name__)

PathLike = str | os.PathLike[str]
AnyCamera = Camera | Any  # a descloc Camera or a pycolmap.Camera

TRAIN = "train cameras"
GROUND_TRUTH = "ground truth"
GROUP_COLOURS = {TRAIN: "#7f7f7f", GROUND_TRUTH: "#000000"}  # methods: their Style
MAX_POINTS = 100_000  # the map's points drawn at most (a seeded random subset)
FRUSTUM_FRACTION = 0.6  # a frustum's depth as a share of the median train camera spacing
# a polyline through the 8 edges of the pyramid of frustum_corners (apex 0, corners 1-4),
# retracing one edge; each frustum is drawn as these vertices and then a gap (NaN)
FRUSTUM_PATH = (1, 0, 2, 1, 4, 0, 3, 4, 3, 2)
FRUSTUM_STRIDE = len(FRUSTUM_PATH) + 1
DIV_ID = "descloc-view"
SUMMARY_ID = "descloc-view-summary"
ERRORS_ID = "descloc-view-errors"
RENDERED_ID = "descloc-view-rendered"

# first in the body: every JavaScript error of the page lands in the errors element
_ERROR_CAPTURE = f"""
(function () {{
  var errors = [];
  function record(what) {{
    errors.push(String(what));
    document.getElementById("{ERRORS_ID}").textContent = JSON.stringify(errors);
  }}
  window.addEventListener("error", function (e) {{
    record("error: " + (e.message || e) + " at " + (e.filename || "?") + ":" + (e.lineno || 0));
  }});
  window.addEventListener("unhandledrejection", function (e) {{
    record("unhandled rejection: " + ((e.reason && e.reason.message) || e.reason));
  }});
  var consoleError = console.error;
  console.error = function () {{
    record("console.error: " + Array.prototype.join.call(arguments, " "));
    return consoleError.apply(console, arguments);
  }};
}})();
"""

# run by plotly once the figure is drawn ({plot_id}: the graph div's id)
_RENDERED = f"""
var gd = document.getElementById("{{plot_id}}");
var groups = {{}};
gd._fullData.forEach(function (t) {{
  if (!t.meta || !t.meta.group) return;
  var n = t.meta.group === "map" ? t.x.length : Math.round(t.x.length / {FRUSTUM_STRIDE});
  groups[t.meta.group] = {{drawn: n, meta: t.meta.cameras === undefined ? t.meta.points
                                                                        : t.meta.cameras}};
}});
var scene = gd._fullLayout.scene && gd._fullLayout.scene._scene;
var out = document.getElementById("{RENDERED_ID}");
out.textContent = JSON.stringify({{
  traces: gd._fullData.length, groups: groups, webgl: !!(scene && scene.glplot)
}});
out.setAttribute("data-status", "rendered");
"""


def _pycolmap_camera(camera: AnyCamera) -> pycolmap.Camera:
    return camera.to_pycolmap() if isinstance(camera, Camera) else camera


def frustum_corners(pose: Pose, camera: AnyCamera, scale: float) -> np.ndarray:
    """(5, 3) world points of a camera's frustum: the apex (the camera centre), then the
    image's corners (top-left, top-right, bottom-right, bottom-left) at depth ``scale``
    along the optical axis, through the camera model (``cam_from_img``, so a distorted
    camera's corner rays are undistorted)."""
    cam = _pycolmap_camera(camera)
    w, h = float(cam.width), float(cam.height)
    rays = np.asarray(cam.cam_from_img(np.array([[0, 0], [w, 0], [w, h], [0, h]], float)))
    in_cam = scale * np.c_[rays, np.ones(4)]
    centre = pose.center
    return np.vstack([centre, in_cam @ pose.R + centre])  # R^T x_cam + c


def frustum_lines(pose: Pose, camera: AnyCamera, scale: float) -> np.ndarray:
    """(len(FRUSTUM_PATH), 3): a polyline along every edge of :func:`frustum_corners`'s
    pyramid (4 from the apex, 4 around the image rectangle)."""
    return frustum_corners(pose, camera, scale)[list(FRUSTUM_PATH)]


def frustum_scale(centres: np.ndarray, points: np.ndarray | None = None) -> float:
    """A frustum depth that suits the scene: ``FRUSTUM_FRACTION`` of the median distance
    from a camera centre to its nearest other one; with fewer than 2 distinct centres 3 % of
    the map's bounding-box diagonal, else 1."""
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    if len(np.unique(centres, axis=0)) >= 2:
        spacing = median_spacing(np.unique(centres, axis=0))
        if spacing > 0:
            return FRUSTUM_FRACTION * spacing
    if points is not None and len(points):
        diagonal = float(np.linalg.norm(np.ptp(np.asarray(points), axis=0)))
        if diagonal > 0:
            return 0.03 * diagonal
    return 1.0


def subsample(n: int, max_points: int = MAX_POINTS, seed: int = 0) -> np.ndarray:
    """Sorted indices of at most ``max_points`` of ``n`` points: all of them, or a seeded
    random subset (the same for the same ``n``, ``max_points`` and ``seed``)."""
    if n <= max_points:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, size=max_points, replace=False))


def model_cameras(
    rec: pycolmap.Reconstruction, names: Sequence[str]
) -> tuple[dict[str, Pose], dict[str, pycolmap.Camera]]:
    """The poses and cameras of the images ``names`` that the SfM model ``rec`` registered,
    by name, in the order of ``names``."""
    by_name = {im.name: im for im in rec.images.values() if im.has_pose}
    poses, cameras = {}, {}
    for name in names:
        if name in by_name:
            im = by_name[name]
            T = im.cam_from_world()
            poses[name] = Pose(np.asarray(T.rotation.matrix()), np.asarray(T.translation))
            cameras[name] = rec.cameras[im.camera_id]
    return poses, cameras


def _frusta_trace(
    group: str,
    poses: Mapping[str, Pose],
    cameras: Mapping[str, AnyCamera],
    scale: float,
    hover: Mapping[str, str],
    width: float,
) -> go.Scatter3d:
    import plotly.graph_objects as go

    names = list(poses)
    xyz = np.full((len(names), FRUSTUM_STRIDE, 3), np.nan)
    text = []
    for i, name in enumerate(names):
        xyz[i, :-1] = frustum_lines(poses[name], cameras[name], scale)
        text += [hover[name]] * (FRUSTUM_STRIDE - 1) + [""]
    xyz = xyz.reshape(-1, 3)
    return go.Scatter3d(
        x=xyz[:, 0],
        y=xyz[:, 1],
        z=xyz[:, 2],
        mode="lines",
        name=methods.label(group),  # the legend's words; meta keeps the key
        legendgroup=group,
        line={"color": GROUP_COLOURS.get(group) or _method_colour(group), "width": width},
        text=text,
        hovertemplate="%{text}<extra></extra>",
        connectgaps=False,
        meta={"group": group, "cameras": len(names), "images": names},
    )


def _method_colour(method: str) -> str:
    from matplotlib.colors import to_hex

    return to_hex(methods.style(method).colour)


def _map_trace(points: np.ndarray, colors: np.ndarray | None, index: np.ndarray) -> go.Scatter3d:
    import plotly.graph_objects as go

    p = as_float32_local(points, "the 3D view's map")[index]  # WebGL: the local frame
    if colors is None:
        colour: Any = "#a0a0a0"
    else:
        colour = [f"#{r:02x}{g:02x}{b:02x}" for r, g, b in np.asarray(colors)[index].tolist()]
    return go.Scatter3d(
        x=p[:, 0],
        y=p[:, 1],
        z=p[:, 2],
        mode="markers",
        name="map",
        marker={"size": 1.5, "color": colour},
        hoverinfo="skip",
        meta={"group": "map", "points": int(len(index)), "of": int(len(points))},
    )


def view_figure(
    *,
    points: np.ndarray,
    colors: np.ndarray | None,
    train: Mapping[str, Pose],
    gt: Mapping[str, Pose],
    estimates: Mapping[str, Mapping[str, Pose]],
    cameras: Mapping[str, AnyCamera],
    unit: str,
    title: str = "",
    max_points: int = MAX_POINTS,
    seed: int = 0,
    scale: float | None = None,
    frame_offset: Any = (0.0, 0.0, 0.0),
) -> go.Figure:
    """The plotly figure of :func:`write_view`: the map (at most ``max_points``, see
    :func:`subsample`; grey without ``colors``), then one frustum trace per group: train
    cameras, ground truth (none without ``gt``), each method of ``estimates`` (its
    hover text with the position and rotation error where ``gt`` has the image). ``cameras``
    holds every drawn image's intrinsics; ``scale`` is the frustum depth (default
    :func:`frustum_scale` of the train centres). Everything is drawn in the local frame
    (WebGL holds float32); with a non-zero ``frame_offset`` the axes say so ("x - 512000")
    and each camera's hover text gives its centre in the user's frame, in full."""
    import plotly.graph_objects as go

    offset = np.asarray(frame_offset, dtype=np.float64).reshape(3)

    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if scale is None:
        centres = np.array([p.center for p in (train or gt).values()]).reshape(-1, 3)
        scale = frustum_scale(centres, points)
    fig = go.Figure(_map_trace(points, colors, subsample(len(points), max_points, seed)))

    def label(name: str, what: str, pose: Pose) -> str:
        return f"{html.escape(name)}<br>{html.escape(what)}{at(pose)}"

    def at(pose: Pose) -> str:  # the camera centre in the user's frame
        return "<br>at " + " ".join(f"{v:.3f}" for v in pose.center + offset)

    hover = {n: label(n, "train", pose) for n, pose in train.items()}
    fig.add_trace(_frusta_trace(TRAIN, train, cameras, scale, hover, 2))
    if gt:
        hover = {n: label(n, "ground truth", pose) for n, pose in gt.items()}
        fig.add_trace(_frusta_trace(GROUND_TRUTH, gt, cameras, scale, hover, 4))
    for method, est in estimates.items():
        hover = {}
        for name, pose in est.items():
            hover[name] = f"{html.escape(name)}<br>{html.escape(method)}"
            if name in gt:
                position, rotation = pose_errors(gt[name], pose)
                hover[name] += f"<br>error {position:.3g} {html.escape(unit)}, {rotation:.2f} deg"
            hover[name] += at(pose)
        fig.add_trace(_frusta_trace(method, est, cameras, scale, hover, 3))
    axes = {
        f"{a}axis": {"title": {"text": f"{a}{f' - {o:.10g}' if o else ''} ({unit})"}}
        for a, o in zip("xyz", offset, strict=True)
    }
    fig.update_layout(
        title={"text": title},
        template="plotly_white",
        scene={"aspectmode": "data", **axes},
        legend={"itemsizing": "constant"},
        margin={"l": 0, "r": 0, "t": 40 if title else 0, "b": 0},
    )
    return fig


def _json_script(obj: Any) -> str:
    """JSON safe inside a <script> element."""
    return json.dumps(obj).replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def view_html(fig: go.Figure, *, title: str = "") -> str:
    """The page of ``fig``: plotly.js embedded, the error capture first, the summary of what
    was drawn (each trace's ``meta``) and the rendered-state script (module docstring)."""
    summary = [t.meta for t in fig.data]
    div = fig.to_html(
        full_html=False,
        include_plotlyjs=True,
        div_id=DIV_ID,
        post_script=_RENDERED,
        default_height="100vh",
        config={"displaylogo": False, "responsive": True},
    )
    return "\n".join(
        [
            "<!DOCTYPE html>",
            '<html lang="en">',
            '<head><meta charset="utf-8">',
            f"<title>{html.escape(title or 'descloc view')}</title></head>",
            '<body style="margin: 0">',
            f'<div id="{ERRORS_ID}" hidden>[]</div>',
            f'<div id="{RENDERED_ID}" hidden data-status="pending"></div>',
            f'<script type="application/json" id="{SUMMARY_ID}">{_json_script(summary)}</script>',
            f"<script>{_ERROR_CAPTURE}</script>",
            div,
            "</body>",
            "</html>",
            "",
        ]
    )


def write_view(path: PathLike, fig: go.Figure, *, title: str = "") -> Path:
    """The view ``fig`` (:func:`view_figure`) as a self-contained page (:func:`view_html`,
    with ``title``) written atomically to ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(view_html(fig, title=title).encode("utf-8"))  # as its <meta> says
    out = Path(path)
    logger.info(
        "view: %s -> %s (%.1f MB)",
        ", ".join(
            f"{t.meta['group']} {t.meta.get('cameras', t.meta.get('points'))}" for t in fig.data
        ),
        out,
        out.stat().st_size / 1e6,
    )
    return out


__all__ = [
    "FRUSTUM_PATH",
    "frustum_corners",
    "frustum_lines",
    "frustum_scale",
    "model_cameras",
    "subsample",
    "view_figure",
    "view_html",
    "write_view",
]
