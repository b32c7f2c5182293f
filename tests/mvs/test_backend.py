"""The stereo backend dispatch: unknown backends and CUDA without CUDA are refused."""

from __future__ import annotations

from pathlib import Path

import pycolmap
import pytest

from descloc.mvs.backend import run_stereo
from descloc.mvs.options import CpuStereoOptions


def test_run_stereo_backends(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="backend"):
        run_stereo(tmp_path, CpuStereoOptions(), backend="opencl")  # type: ignore[arg-type]
    if not pycolmap.has_cuda:
        with pytest.raises(ValueError, match="CUDA"):
            run_stereo(tmp_path, CpuStereoOptions(), backend="cuda")


def test_cuda_available_needs_a_cuda_build_and_a_device(monkeypatch) -> None:
    """A CUDA build of pycolmap (pycolmap-cuda12) imports on a machine without a GPU: there
    backend auto must still choose the CPU."""
    from descloc.mvs import cuda

    monkeypatch.setattr(pycolmap, "has_cuda", True, raising=False)
    monkeypatch.setattr(pycolmap, "get_num_cuda_devices", lambda: 0, raising=False)
    assert not cuda.cuda_available()
    assert not cuda.uses_cuda("auto", cuda.cuda_available())
    assert cuda.uses_cuda("cuda", cuda.cuda_available())  # asked for: COLMAP refuses
    monkeypatch.setattr(pycolmap, "get_num_cuda_devices", lambda: 1, raising=False)
    assert cuda.cuda_available() and cuda.uses_cuda("auto", True)
    monkeypatch.setattr(pycolmap, "has_cuda", False, raising=False)
    assert not cuda.cuda_available()
    assert not cuda.uses_cuda("auto", cuda.cuda_available())
