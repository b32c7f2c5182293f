"""COLMAP's dense-map format: round trips, the byte layout COLMAP writes, malformed files."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from descloc.mvs.colmap_io import array_bytes, read_array, write_array


def test_array_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    depth = rng.random((7, 5)).astype(np.float32)
    normals = rng.standard_normal((7, 5, 3)).astype(np.float32)
    for a in (depth, normals):
        path = write_array(tmp_path / "sub" / f"a{a.ndim}.bin", a)
        b = read_array(path)
        assert b.dtype == np.float32 and b.shape == a.shape
        np.testing.assert_array_equal(a, b)
    assert not [p for p in (tmp_path / "sub").iterdir() if p.name.startswith(".")]  # no temps
    # float64 input is stored as float32; overwriting replaces the file
    write_array(tmp_path / "sub" / "a2.bin", depth.astype(np.float64) * 2)
    np.testing.assert_array_equal(read_array(tmp_path / "sub" / "a2.bin"), depth * 2)


def test_array_layout_is_colmaps(tmp_path: Path) -> None:
    """Header ``width&height&channels&``, then float32 little-endian, channel planes, rows."""
    h, w, c = 2, 3, 3
    a = np.arange(h * w * c, dtype=np.float32).reshape(h, w, c)
    data = array_bytes(a)
    assert data.startswith(b"3&2&3&")
    body = data[len(b"3&2&3&") :]
    assert len(body) == 4 * h * w * c
    values = struct.unpack(f"<{h * w * c}f", body)
    for ch in range(c):
        for row in range(h):
            for col in range(w):
                assert values[ch * w * h + row * w + col] == a[row, col, ch]
    # a file written byte by byte as COLMAP's Mat<float>::Write does
    depth = [[1.5, -2.0], [0.0, 3.25]]
    raw = b"2&2&1&" + struct.pack("<4f", 1.5, -2.0, 0.0, 3.25)
    (tmp_path / "d.bin").write_bytes(raw)
    np.testing.assert_array_equal(read_array(tmp_path / "d.bin"), np.array(depth, np.float32))
    assert (tmp_path / "d.bin").read_bytes() == array_bytes(np.array(depth))


def test_array_errors(tmp_path: Path) -> None:
    (tmp_path / "short.bin").write_bytes(b"2&2&1&" + struct.pack("<3f", 1, 2, 3))
    with pytest.raises(ValueError, match="holds 3"):
        read_array(tmp_path / "short.bin")
    (tmp_path / "junk.bin").write_bytes(b"PLY\x00\x01")
    with pytest.raises(ValueError):
        read_array(tmp_path / "junk.bin")
    with pytest.raises(ValueError):
        write_array(tmp_path / "x.bin", np.zeros(4))
