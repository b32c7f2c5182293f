"""Rule ``synthesize_scene``: render the embedded synthetic scene (images, exact intrinsics and
poses, a laser-scanner cloud) into ``results/{dataset}/scene``."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from descloc.synthetic.scene import SceneOptions, generate_scene
from descloc.utils.logs import job_logging

PathLike = str | os.PathLike[str]


def main(
    options: Mapping[str, Any], *, scene: PathLike, threads: int = 1, log: PathLike | None = None
) -> Path:
    """The scene of ``options["synthetic"]`` (the config section) and ``options["seed"]``,
    ``threads`` images rendered at a time."""
    with job_logging(log, step="synthesize_scene", dataset=options["dataset"]):
        generate_scene(
            Path(scene),
            SceneOptions(seed=int(options["seed"]), **options["synthetic"]),
            threads=threads,
        )
    return Path(scene)
