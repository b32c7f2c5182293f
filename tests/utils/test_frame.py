"""The local frame's choice of offset and its float32 guard."""

from __future__ import annotations

import numpy as np
import pytest

from descloc.utils.frame import as_float32_local, choose_offset


def test_the_offset_is_the_rounded_centre_only_where_coordinates_are_large() -> None:
    pts = np.array([[512_310.0, 5_401_190.0, 250.0], [512_350.0, 5_401_230.0, 260.0]])
    assert choose_offset(pts).tolist() == [512_300.0, 5_401_200.0, 0.0]
    assert choose_offset(pts - pts[0]).tolist() == [0.0, 0.0, 0.0]


def test_float32_refuses_coordinates_that_skipped_the_offset() -> None:
    """A point at survey coordinates reaching a float32 store is a bug, named (before: cast
    silently, to 0.5 m at 5.4e6 m)."""
    np.testing.assert_array_equal(as_float32_local([[1.5, -2.0, 3.0]], "x"), [[1.5, -2.0, 3.0]])
    with pytest.raises(ValueError, match="not in the local frame"):
        as_float32_local([[512_300.0, 5_401_200.0, 0.0]], "the map's 3D keypoints")
