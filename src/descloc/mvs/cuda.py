"""Whether the dense stage's stereo runs on COLMAP's CUDA PatchMatch. Light (pycolmap only):
the workflow decides it at parse time, for the scheduler's GPU request
(:func:`descloc.scheduling.mvs_uses_gpu`), and :mod:`descloc.mvs.backend` when it runs."""

from __future__ import annotations

import pycolmap


def cuda_available() -> bool:
    """Whether COLMAP's CUDA PatchMatch can run here: pycolmap is a CUDA build (the
    ``pycolmap-cuda12`` wheel; the plain ``pycolmap`` wheel is not) and sees a CUDA device
    (a CUDA build imports on a machine without a GPU, and sees none there)."""
    if not pycolmap.has_cuda:
        return False
    count = getattr(pycolmap, "get_num_cuda_devices", None)
    return count is None or int(count()) > 0


def uses_cuda(backend: str, has_cuda: bool) -> bool:
    """Whether stereo runs on COLMAP's CUDA PatchMatch: backend ``cuda``, or ``auto`` where
    CUDA is available (``has_cuda``: :func:`cuda_available` on the machine that decides)."""
    return backend == "cuda" or (backend == "auto" and has_cuda)
