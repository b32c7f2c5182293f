"""The 3D view: frustum geometry under the world-to-camera convention, what the figure and
the written page hold per group, the map's subsampling and colours, the step on workflow
files with and without ground truth."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from fixtures.view_scene import CAMERA, scene_figure, view_scene, write_scene_files

from descloc.data import Camera
from descloc.evaluation import scene_view
from descloc.evaluation.scene_view import (
    FRUSTUM_PATH,
    FRUSTUM_STRIDE,
    GROUND_TRUTH,
    SUMMARY_ID,
    TRAIN,
    frustum_corners,
    frustum_lines,
    frustum_scale,
    subsample,
    view_figure,
    write_view,
)
from descloc.localization import methods
from descloc.steps import view3d as view3d_step
from descloc.utils.geometry import Pose


def _groups(fig) -> dict[str, dict]:
    return {t.meta["group"]: t.meta for t in fig.data}


def _summary(page: str) -> list[dict]:
    m = re.search(rf'<script type="application/json" id="{SUMMARY_ID}">(.*?)</script>', page)
    assert m is not None
    return json.loads(m.group(1))


def test_frustum_apex_is_the_centre_and_its_axis_the_viewing_direction() -> None:
    """For non-identity poses: the apex is c = -R^T t, the base's centre lies at depth
    ``scale`` along R^T [0, 0, 1] (principal point at the image centre), and each corner
    projects back onto its image corner."""
    scene = view_scene()
    for pose in [*scene.train.values(), *scene.gt.values()]:
        assert not np.allclose(pose.R, np.eye(3))
        corners = frustum_corners(pose, CAMERA, 0.7)
        np.testing.assert_allclose(corners[0], -pose.R.T @ pose.t, atol=1e-12)
        axis = corners[1:].mean(axis=0) - corners[0]
        np.testing.assert_allclose(axis, 0.7 * (pose.R.T @ [0.0, 0.0, 1.0]), atol=1e-12)
        np.testing.assert_allclose(axis / 0.7, pose.viewing_direction, atol=1e-12)
        in_cam = pose.transform(corners[1:])
        np.testing.assert_allclose(in_cam[:, 2], 0.7, atol=1e-12)  # depth = scale
        uv = CAMERA.to_pycolmap().img_from_cam(in_cam)
        np.testing.assert_allclose(uv, [[0, 0], [64, 0], [64, 48], [0, 48]], atol=1e-9)


def test_frustum_of_a_distorted_camera_ends_on_the_image_corners() -> None:
    pose = Pose.from_center(view_scene().train["train/03.png"].R, [1.0, 2.0, 3.0])
    cam = Camera(model="SIMPLE_RADIAL", width=64, height=48, params=(50.0, 30.0, 20.0, 0.1))
    uv = cam.to_pycolmap().img_from_cam(pose.transform(frustum_corners(pose, cam, 2.0)[1:]))
    np.testing.assert_allclose(uv, [[0, 0], [64, 0], [64, 48], [0, 48]], atol=1e-6)


def test_frustum_lines_draw_every_edge_of_the_pyramid() -> None:
    edges = {frozenset(e) for e in zip(FRUSTUM_PATH, FRUSTUM_PATH[1:], strict=False)}
    apex = {frozenset((0, k)) for k in range(1, 5)}
    rectangle = {frozenset((k, k % 4 + 1)) for k in range(1, 5)}
    assert edges == apex | rectangle
    pose = view_scene().gt["query/00.png"]
    lines = frustum_lines(pose, CAMERA, 1.0)
    np.testing.assert_array_equal(lines, frustum_corners(pose, CAMERA, 1.0)[list(FRUSTUM_PATH)])


def test_frustum_scale_follows_the_camera_spacing() -> None:
    centres = np.array([[0.0, 0, 0], [2.0, 0, 0], [4.0, 0, 0], [4.0, 3.0, 0]])
    assert frustum_scale(centres) == pytest.approx(scene_view.FRUSTUM_FRACTION * 2.0)
    assert frustum_scale(10 * centres) == pytest.approx(10 * frustum_scale(centres))
    box = np.array([[0.0, 0, 0], [3.0, 4.0, 0]])
    assert frustum_scale(centres[:1], box) == pytest.approx(0.03 * 5.0)  # one camera
    assert frustum_scale(np.zeros((0, 3))) == 1.0


def test_figure_has_one_frustum_trace_per_group_with_its_cameras() -> None:
    scene = view_scene()
    fig = scene_figure(scene, unit="m")
    groups = _groups(fig)
    assert list(groups) == ["map", TRAIN, GROUND_TRUTH, "descriptor_matcher", "sfm_baseline"]
    labels = [methods.label(g) for g in groups]  # the legend speaks words
    assert [t.name for t in fig.data][1:] == labels[1:]
    counts = {g: m.get("cameras") for g, m in groups.items()}
    assert counts == {"map": None, TRAIN: 7, GROUND_TRUTH: 3, "descriptor_matcher": 3,
                      "sfm_baseline": 2}  # fmt: skip
    assert groups[TRAIN]["images"] == list(scene.train)
    for t in fig.data[1:]:
        assert len(t.x) == FRUSTUM_STRIDE * t.meta["cameras"]
        assert np.isnan(np.asarray(t.x, float)[FRUSTUM_STRIDE - 1 :: FRUSTUM_STRIDE]).all()
    # hover: the image, the method, the error where the ground truth is known
    dm = fig.data[3]
    at = " ".join(f"{v:.3f}" for v in scene.estimates["descriptor_matcher"]["query/00.png"].center)
    assert dm.text[0] == f"query/00.png<br>descriptor_matcher<br>error 0.1 m, 0.00 deg<br>at {at}"
    assert fig.data[1].text[0].startswith("train/00.png<br>train<br>at ")
    scene_layout = fig.layout.scene
    assert scene_layout.aspectmode == "data"
    assert [scene_layout[f"{a}axis"].title.text for a in "xyz"] == ["x (m)", "y (m)", "z (m)"]


def test_survey_coordinates_are_drawn_local_and_labelled_in_full() -> None:
    """With a frame offset (survey coordinates): the traces stay in the local frame (WebGL's
    float32), the axes name the offset and the hover gives each centre in the user's frame
    (before: no offset anywhere, a user could not read their coordinates off the view)."""
    scene = view_scene()
    offset = np.array([512_000.0, 5_401_000.0, 0.0])
    kw = dict(points=scene.points, colors=None, train=scene.train, gt=scene.gt,
              estimates=scene.estimates, cameras=scene.cameras, unit="m")  # fmt: skip
    local, survey = view_figure(**kw), view_figure(**kw, frame_offset=offset)
    for a, b in zip(local.data, survey.data, strict=True):
        np.testing.assert_array_equal(np.asarray(a.x, float), np.asarray(b.x, float))
    titles = [survey.layout.scene[f"{a}axis"].title.text for a in "xyz"]
    assert titles == ["x - 512000 (m)", "y - 5401000 (m)", "z (m)"]
    c = scene.estimates["descriptor_matcher"]["query/00.png"].center + offset
    assert survey.data[3].text[0].endswith("<br>at " + " ".join(f"{v:.3f}" for v in c))
    assert c[1] > 5e6


def test_written_page_is_self_contained_and_summarises_what_was_drawn(tmp_path: Path) -> None:
    scene = view_scene()
    fig = scene_figure(scene, unit="model units", title="tiny <view>")
    path = write_view(tmp_path / "plots" / "view.html", fig, title="tiny <view>")
    assert path == tmp_path / "plots" / "view.html"
    assert [p.name for p in path.parent.iterdir()] == ["view.html"]  # no temporary left
    page = path.read_text(encoding="utf-8")
    assert "<title>tiny &lt;view&gt;</title>" in page
    assert not re.search(r"<script[^>]*\bsrc=", page), "no external script: plotly.js embedded"
    assert "Plotly.newPlot" in page
    assert len(page) > 3_000_000  # plotly.js itself is several MB
    summary = {m["group"]: m for m in _summary(page)}
    assert {g: m.get("cameras") for g, m in summary.items() if g != "map"} == {
        TRAIN: 7, GROUND_TRUTH: 3, "descriptor_matcher": 3, "sfm_baseline": 2
    }  # fmt: skip
    assert summary["map"] == {"group": "map", "points": 500, "of": 500}
    assert '"title":{"text":"x (model units)"}' in page


def test_map_is_subsampled_deterministically_in_its_colours() -> None:
    scene = view_scene(n_points=2000)

    def draw(seed: int = 0, colors: np.ndarray | None = scene.colors):
        return view_figure(
            points=scene.points,
            colors=colors,
            train=scene.train,
            gt={},
            estimates={},
            cameras=scene.cameras,
            unit="m",
            max_points=300,
            seed=seed,
        ).data[0]

    a, b = draw(), draw()
    assert a.meta == {"group": "map", "points": 300, "of": 2000}
    index = subsample(2000, 300, 0)
    assert len(np.unique(index)) == 300 and (np.diff(index) > 0).all()
    np.testing.assert_array_equal(a.x, b.x)  # the same subset every time
    np.testing.assert_allclose(a.x, scene.points[index, 0].astype(np.float32))
    np.testing.assert_allclose(a.z, scene.points[index, 2].astype(np.float32))
    expected = ["#{:02x}{:02x}{:02x}".format(*c) for c in scene.colors[index].tolist()]
    assert list(a.marker.color) == expected
    assert not np.array_equal(draw(seed=1).x, a.x)
    assert draw(colors=None).marker.color == "#a0a0a0"  # a map without colours: grey
    np.testing.assert_array_equal(subsample(10, 300), np.arange(10))  # small maps whole


def test_without_ground_truth_no_gt_frusta_and_no_errors() -> None:
    scene = view_scene()
    fig = view_figure(
        points=scene.points,
        colors=None,
        train=scene.train,
        gt={},
        estimates=scene.estimates,
        cameras=scene.cameras,
        unit="model units",
    )
    groups = _groups(fig)
    assert GROUND_TRUTH not in groups and groups[TRAIN]["cameras"] == 7
    assert all("error" not in s for t in fig.data[2:] for s in t.text)


@pytest.mark.parametrize("ground_truth", [True, False])
def test_step_draws_the_models_train_cameras_and_the_queries(
    tmp_path: Path, ground_truth: bool
) -> None:
    """From workflow files: the train cameras are the model's (train images only, though it
    holds the queries too); the ground truth is drawn only where dataset.json says the
    dataset has one; the unit is the dataset's."""
    scene = view_scene()
    inputs = write_scene_files(scene, tmp_path / "in", ground_truth=ground_truth)
    out = view3d_step.main(
        {"dataset": "tiny", "methods": ["descriptor_matcher", "sfm_baseline"]},
        **inputs,
        view=tmp_path / "plots" / "view.html",
    )
    page = out.read_text(encoding="utf-8")
    summary = {m["group"]: m for m in _summary(page)}
    expected = {TRAIN: 7, "descriptor_matcher": 3, "sfm_baseline": 2}
    if ground_truth:
        expected[GROUND_TRUTH] = 3
    assert {g: m["cameras"] for g, m in summary.items() if g != "map"} == expected
    assert summary[TRAIN]["images"] == list(scene.train)
    assert summary["map"]["points"] == 500
    unit = "m" if ground_truth else "model units"
    assert f'"title":{{"text":"x ({unit})"}}' in page
    assert ("error 0.1 m" in page) == ground_truth
