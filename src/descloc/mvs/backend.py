"""The stereo backend: COLMAP's CUDA PatchMatch where pycolmap has CUDA, else the CPU backend
of :mod:`descloc.mvs.cpu_stereo`; both write COLMAP's depth and normal maps into the
workspace."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import pycolmap

from descloc.mvs.cpu_stereo import run_cpu_stereo
from descloc.mvs.cuda import cuda_available, uses_cuda
from descloc.mvs.options import CpuStereoOptions

logger = logging.getLogger(__name__)


def run_stereo(
    workspace: Path,
    options: CpuStereoOptions,
    *,
    backend: Literal["auto", "cuda", "cpu"] = "auto",
    image_names: Sequence[str] | None = None,
    resume: bool = False,
) -> list[str] | None:
    """Dense maps of a workspace with COLMAP's CUDA PatchMatch (``cuda``, or ``auto`` where
    pycolmap has CUDA) or :func:`run_cpu_stereo`. Returns the CPU backend's processed names,
    None for CUDA (it processes ``stereo/patch-match.cfg``). ``resume`` (CPU backend) keeps the
    photometric maps already on disk, see :func:`run_cpu_stereo`."""
    if backend not in ("auto", "cuda", "cpu"):
        raise ValueError(f"Unknown stereo backend {backend!r}")
    if uses_cuda(backend, cuda_available()):
        pm = pycolmap.PatchMatchOptions(
            geom_consistency=True,
            window_radius=options.window_radius,
            min_triangulation_angle=options.min_triangulation_angle_deg,
            filter_min_num_consistent=options.geom_consistency_views,
            filter_geom_consistency_max_cost=options.geom_max_reproj_px,
        )
        logger.info("stereo: COLMAP PatchMatch (CUDA) on %s", workspace)
        pycolmap.patch_match_stereo(str(workspace), options=pm)
        return None
    return run_cpu_stereo(
        Path(workspace),
        options,
        image_names=list(image_names) if image_names is not None else None,
        resume=resume,
    )
