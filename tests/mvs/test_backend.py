"""The stereo backend dispatch: unknown backends and CUDA without CUDA are refused."""

from __future__ import annotations

from pathlib import Path

import pycolmap
import pytest

from descloc.mvs.backend import run_stereo
from descloc.mvs.cpu_stereo import CpuStereoOptions


def test_run_stereo_backends(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="backend"):
        run_stereo(tmp_path, CpuStereoOptions(), backend="opencl")  # type: ignore[arg-type]
    if not pycolmap.has_cuda:
        with pytest.raises(ValueError, match="CUDA"):
            run_stereo(tmp_path, CpuStereoOptions(), backend="cuda")
