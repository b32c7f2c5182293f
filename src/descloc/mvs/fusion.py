"""COLMAP's stereo fusion of the geometric maps, and its visibility file: which images made
each fused point (the only record of it: the Reconstruction ``pycolmap.stereo_fusion`` returns
has no tracks)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pycolmap
from numpy.typing import NDArray


def fuse(workspace: Path, output: Path, options: pycolmap.StereoFusionOptions) -> Path:
    """COLMAP's stereo fusion of the geometric maps: writes ``output`` (PLY) and
    ``output.vis``; returns ``output``."""
    workspace, output = Path(workspace), Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = output.with_name(f".{output.name}.tmp.ply")
    pycolmap.stereo_fusion(
        output_path=str(tmp),
        workspace_path=str(workspace),
        input_type="geometric",
        options=options,
        output_type="PLY",
    )
    tmp_vis = Path(f"{tmp}.vis")
    if not tmp.is_file() or not tmp_vis.is_file():
        raise RuntimeError(f"stereo fusion wrote no {tmp} / {tmp_vis}")
    tmp_vis.replace(f"{output}.vis")
    tmp.replace(output)
    return output


def read_visibility(vis_path: Path) -> list[NDArray[np.uint32]]:
    """COLMAP's ``fused.ply.vis``: uint64 point count, then per point a uint32 count n and n
    uint32 image indices (positions in the workspace model's registered images)."""
    data = Path(vis_path).read_bytes()
    if len(data) < 8:
        raise ValueError(f"{vis_path}: truncated visibility file")
    (count,) = np.frombuffer(data[:8], "<u8")
    words = np.frombuffer(data, "<u4", offset=8)
    out = []
    pos = 0
    for _ in range(int(count)):
        if pos >= len(words):
            raise ValueError(f"{vis_path}: truncated after {len(out)} of {count} points")
        n = int(words[pos])
        out.append(words[pos + 1 : pos + 1 + n])
        pos += 1 + n
    if pos != len(words):
        raise ValueError(f"{vis_path}: {len(words) - pos} trailing words")
    return out


def read_fused_visibility(vis_path: Path, images_path: Path) -> list[list[str]]:
    """Per fused point, the names of the images whose depth maps made it: ``fused.ply.vis``
    (indices) with ``fused.ply.images.txt`` (one name per line, the index order), both as
    :func:`descloc.mvs.dense.reconstruct_dense` writes them.

    The ``.vis`` indices are positions in COLMAP's MVS model, i.e. in ``reg_image_ids()`` of
    the workspace's ``sparse/`` model as read from disk (ordered by image id, not by name);
    tested against the depth maps in ``tests/mvs/test_fusion.py``. The Reconstruction that
    ``pycolmap.stereo_fusion`` returns holds the fused points without tracks, so this file is
    the only record of a point's images."""
    images_path = Path(images_path)
    if not images_path.is_file():
        raise FileNotFoundError(f"No image list at {images_path}")
    names = images_path.read_text().split("\n")[:-1]
    out = []
    for idx in read_visibility(Path(vis_path)):
        if idx.size and int(idx.max()) >= len(names):
            raise ValueError(
                f"{vis_path}: image index {int(idx.max())} but {images_path} names "
                f"{len(names)} images"
            )
        out.append([names[int(k)] for k in idx])
    return out
