"""The small synthetic scene the tests of ``descloc.synthetic`` share: 8 train and 3 query
images at 640x480, 20,000 scanner points, otherwise the default options."""

from __future__ import annotations

from pathlib import Path

import pytest

from descloc.synthetic.scene import SceneOptions, generate_scene

SMALL = SceneOptions(n_train=8, n_query=3, scanner_points=20_000)


@pytest.fixture(scope="session")
def scene_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate_scene(tmp_path_factory.mktemp("synthetic") / "scene", SMALL, threads=2)
