"""The 3D view in a real headless browser (Debian's ``chromium``, WebGL through SwiftShader):
the page loads without a JavaScript error, plotly draws every group with its cameras in a
WebGL scene, and the screenshot shows the map. Skipped without ``chromium`` on PATH, unless
``DESCLOC_REQUIRE_CHROMIUM=1``: then that fails."""

from __future__ import annotations

import html
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fixtures.view_scene import scene_figure, view_scene
from PIL import Image

from descloc.evaluation.scene_view import (
    ERRORS_ID,
    GROUND_TRUTH,
    RENDERED_ID,
    TRAIN,
    write_view,
)

pytestmark = pytest.mark.slow

FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--hide-scrollbars",
    "--window-size=1200,900",
    "--virtual-time-budget=15000",
]


def _chromium() -> str:
    path = shutil.which("chromium")
    if path is None:
        why = "chromium not on PATH (apt-get install -y chromium): the browser test cannot run"
        if os.environ.get("DESCLOC_REQUIRE_CHROMIUM") == "1":
            pytest.fail(f"DESCLOC_REQUIRE_CHROMIUM=1 but {why}")
        print(why)
        pytest.skip(why)
    return path


def _run(page: Path, profile: Path, *args: str) -> subprocess.CompletedProcess[str]:
    cmd = [_chromium(), *FLAGS, f"--user-data-dir={profile}", *args, page.as_uri()]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def _element(dom: str, element_id: str) -> tuple[str, str]:
    """The attributes and the text of the element ``element_id`` in the dumped DOM."""
    m = re.search(rf'<div id="{element_id}"([^>]*)>(.*?)</div>', dom, flags=re.DOTALL)
    assert m is not None, f"no #{element_id} in the page"
    return m.group(1), html.unescape(m.group(2))


def _rendered(page: Path, profile: Path) -> dict:
    """What the page recorded once plotly drew it (groups, WebGL), after checking that it
    recorded no JavaScript error and finished drawing."""
    dom = _run(page, profile, "--dump-dom").stdout
    _, errors = _element(dom, ERRORS_ID)
    assert json.loads(errors) == [], errors
    attributes, rendered = _element(dom, RENDERED_ID)
    assert 'data-status="rendered"' in attributes, "plotly never finished drawing"
    state = json.loads(rendered)
    assert state["webgl"], "no WebGL scene: the 3D plot did not initialise"
    return state


@pytest.fixture(scope="module")
def page(tmp_path_factory: pytest.TempPathFactory) -> Path:
    scene = view_scene(n_points=3000)
    fig = scene_figure(scene, scale_points=2, unit="m", title="tiny")
    return write_view(tmp_path_factory.mktemp("view") / "view.html", fig, title="tiny")


def test_page_renders_every_group_without_javascript_errors(page: Path, tmp_path: Path) -> None:
    state = _rendered(page, tmp_path / "profile")
    drawn = {group: v["drawn"] for group, v in state["groups"].items()}
    assert drawn == {"map": 3000, TRAIN: 7, GROUND_TRUTH: 3, "descriptor_matcher": 3,
                     "sfm_baseline": 2}  # fmt: skip
    assert all(v["drawn"] == v["meta"] for v in state["groups"].values())


def test_screenshot_shows_the_coloured_map(page: Path, tmp_path: Path) -> None:
    """Not a blank page: the map's random colours (saturated, many distinct) are on screen,
    which only a drawn WebGL scene puts there (the legend and axes are grey and black)."""
    shot = tmp_path / "view.png"
    _run(page, tmp_path / "profile", f"--screenshot={shot}")
    rgb = np.asarray(Image.open(shot).convert("RGB")).reshape(-1, 3).astype(int)
    saturated = rgb[rgb.max(axis=1) - rgb.min(axis=1) > 60]
    assert len(np.unique(saturated, axis=0)) > 300, "no map in the screenshot"


RESULTS = Path(__file__).resolve().parents[2] / "results"


@pytest.mark.parametrize("dataset", ["synthetic", "synthetic_ci"])
def test_the_view_of_a_run_draws_its_cameras(dataset: str, tmp_path: Path) -> None:
    """A workflow run's view.html (the default scene's: 72 train and 18 query cameras; CI's
    reduced scene's: 24 and 6), where this checkout has run it: no JavaScript error, every
    train camera of the split, the ground truth of every query and each method's registered
    estimates drawn in a WebGL scene."""
    import pandas as pd

    from descloc.data import images_in, read_split
    from descloc.localization.results import is_registered

    page = RESULTS / dataset / "plots" / "view.html"
    if not page.is_file():
        why = f"{page} is not there: run the workflow for {dataset} first"
        print(why)
        pytest.skip(why)
    split = read_split(RESULTS / dataset / "dataset" / "split.csv")
    want = {TRAIN: len(images_in(split, "train")), GROUND_TRUTH: len(images_in(split, "query"))}
    for poses in sorted((RESULTS / dataset / "localize").glob("*/poses.csv")):
        registered = pd.read_csv(poses)["registered"].map(is_registered)
        want[poses.parent.name] = int(registered.sum())
    state = _rendered(page, tmp_path / "profile")
    drawn = {group: v["drawn"] for group, v in state["groups"].items() if group != "map"}
    assert drawn == want
    if dataset == "synthetic":
        assert want[TRAIN] == 72 and want[GROUND_TRUTH] == 18
