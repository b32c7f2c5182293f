"""COLMAP's dense-map file format (``stereo/depth_maps/*.bin``, ``stereo/normal_maps/*.bin``).

A text header ``width&height&channels&`` followed directly by little-endian float32 data,
stored channel-plane by channel-plane, each plane row-major (COLMAP's ``mvs::Mat<float>``:
element ``(row, col, channel)`` is at ``channel * width * height + row * width + col``).
Depth maps have one channel, normal maps three.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from descloc.utils.io import atomic_path

_MAX_HEADER = 128  # bytes; a header is three decimal integers and three '&'


def _parse_header(head: bytes, path: Path) -> tuple[int, int, int, int]:
    """(width, height, channels, data offset) of a COLMAP array file."""
    fields: list[int] = []
    start = 0
    for _ in range(3):
        amp = head.find(b"&", start)
        if amp < 0:
            raise ValueError(f"{path}: not a COLMAP array file (header {head[:40]!r})")
        token = head[start:amp].strip()
        if not token.isdigit():
            raise ValueError(f"{path}: bad COLMAP array header field {token!r}")
        fields.append(int(token))
        start = amp + 1
    width, height, channels = fields
    return width, height, channels, start


def read_array(path: str | os.PathLike[str]) -> NDArray[np.float32]:
    """A COLMAP dense map: (H, W) for one channel, (H, W, C) for several, float32."""
    path = Path(path)
    with path.open("rb") as f:
        head = f.read(_MAX_HEADER)
        width, height, channels, offset = _parse_header(head, path)
        f.seek(offset)
        data = np.fromfile(f, dtype="<f4")
    expected = width * height * channels
    if data.size != expected:
        raise ValueError(
            f"{path}: header says {width}x{height}x{channels} = {expected} floats, "
            f"file holds {data.size}"
        )
    array = data.astype(np.float32, copy=False).reshape(channels, height, width)
    if channels == 1:
        return array[0]
    return np.ascontiguousarray(array.transpose(1, 2, 0))


def array_bytes(array: NDArray[np.floating]) -> bytes:
    """The file contents :func:`write_array` writes for ``array`` (H x W or H x W x C)."""
    a = np.asarray(array)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or a.shape[2] < 1:
        raise ValueError(f"Expected an H x W or H x W x C array, got shape {a.shape}")
    height, width, channels = a.shape
    header = f"{width}&{height}&{channels}&".encode("ascii")
    planes = np.ascontiguousarray(a.transpose(2, 0, 1), dtype="<f4")
    return header + planes.tobytes()


def write_array(path: str | os.PathLike[str], array: NDArray[np.floating]) -> Path:
    """Write ``array`` (H x W or H x W x C) in COLMAP's format, atomically (temp + rename)."""
    path = Path(path)
    data = array_bytes(array)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path
