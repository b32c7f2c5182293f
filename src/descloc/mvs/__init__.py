"""Dense reconstruction: COLMAP's dense-map format, a CPU stereo backend, COLMAP's fusion.

Modules: ``colmap_io`` (the depth and normal map files), ``cpu_stereo`` (the CPU backend's
options and run; its steps in ``views``, ``ncc``, ``sweep``, ``refine``, ``photometric`` and
``geometric``), ``backend`` (CUDA PatchMatch or the CPU backend), ``fusion`` (COLMAP's fusion and
its visibility file) and ``dense`` (the dense stage over a stamped workspace). The names below
are re-exported for convenience; code in the package imports them from their modules.
"""

from descloc.mvs.backend import run_stereo
from descloc.mvs.colmap_io import read_array, write_array
from descloc.mvs.cpu_stereo import CpuStereoOptions, run_cpu_stereo
from descloc.mvs.fusion import fuse, read_fused_visibility, read_visibility

__all__ = [
    "CpuStereoOptions",
    "fuse",
    "read_array",
    "read_fused_visibility",
    "read_visibility",
    "run_cpu_stereo",
    "run_stereo",
    "write_array",
]
