"""Dense reconstruction: COLMAP's dense-map format, a CPU stereo backend, COLMAP's fusion.

Modules: ``colmap_io`` (the depth and normal map files), ``cpu_stereo`` (the CPU backend's
run; its options in ``options``, its steps in ``views``, ``ncc``, ``sweep``, ``patchmatch``,
``photometric`` and ``geometric``), ``cuda`` (whether COLMAP's CUDA PatchMatch runs),
``backend`` (CUDA PatchMatch or the CPU backend), ``fusion`` (COLMAP's fusion and its
visibility file) and ``dense`` (the dense stage over a stamped workspace). The names below
are re-exported for convenience,
imported on first use (the workflow imports ``descloc.mvs.cuda`` at parse time, which must not
load the CPU stereo's numba kernels); code in the package imports them from their modules.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "CpuStereoOptions": "options",
    "fuse": "fusion",
    "read_array": "colmap_io",
    "read_fused_visibility": "fusion",
    "read_visibility": "fusion",
    "run_cpu_stereo": "cpu_stereo",
    "run_stereo": "backend",
    "write_array": "colmap_io",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
