"""Every camera of the designed train and query paths sees the scene, rich in texture."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from fixtures.synthetic_files import read_depth, read_poses


def test_every_image_sees_the_scene(scene_dir: Path) -> None:
    for name in read_poses(scene_dir):
        depth = read_depth(scene_dir, name)
        assert np.mean(depth > 0) > 0.6, name
        valid = depth[depth > 0]
        assert valid.min() > 0.5 and np.median(valid) < 25.0, name
        img = cv2.imread(str(scene_dir / "images" / name), cv2.IMREAD_GRAYSCALE)
        assert img is not None
        sift = cv2.SIFT_create()
        assert len(sift.detect(img, None)) > 500, name  # texture rich at 640x480
