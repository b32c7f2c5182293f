"""Dense reconstruction: COLMAP's dense-map format, a CPU stereo backend, COLMAP's fusion."""

from descloc.mvs.colmap_io import read_array, write_array
from descloc.mvs.cpu_stereo import (
    CpuStereoOptions,
    fuse,
    read_fused_visibility,
    read_visibility,
    run_cpu_stereo,
    run_stereo,
)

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
