"""The dense map: undistortion, multi-view stereo (COLMAP's CUDA PatchMatch or our CPU
backend), COLMAP's stereo fusion, removal of points made only by query images, and
statistical outlier removal. Or, where a dataset gives one, a scanner's cloud as the map."""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pycolmap

from descloc.io import write_json, write_text
from descloc.mvs import CpuStereoOptions, fuse, read_visibility, run_stereo
from descloc.pointcloud import (
    PointCloud,
    keep_train_supported,
    median_spacing,
    read_point_cloud,
    statistical_outlier_removal,
    write_ply,
)

logger = logging.getLogger(__name__)


@dataclass(kw_only=True)
class FusionOptions:
    """COLMAP stereo-fusion settings (pycolmap.StereoFusionOptions)."""

    min_num_pixels: int = 5  # a fused point needs this many consistent pixels
    max_reproj_error: float = 2.0  # pixels
    max_depth_error: float = 0.01  # relative
    max_normal_error: float = 10.0  # degrees

    def to_pycolmap(self, num_threads: int) -> pycolmap.StereoFusionOptions:
        opts = pycolmap.StereoFusionOptions()
        opts.min_num_pixels = self.min_num_pixels
        opts.max_reproj_error = self.max_reproj_error
        opts.max_depth_error = self.max_depth_error
        opts.max_normal_error = self.max_normal_error
        opts.num_threads = num_threads
        return opts


@dataclass(kw_only=True)
class DenseOptions:
    """Options of :func:`reconstruct_dense`."""

    backend: Literal["auto", "cuda", "cpu"] = "auto"  # auto: CUDA PatchMatch where pycolmap has it
    mode: Literal["paper", "strict"] = "paper"  # paper: MVS on all images, then drop points
    # made only by query images; strict: MVS on the train images alone
    max_image_size: int = 1200  # undistorted images are at most this wide/high (pixels)
    num_threads: int = 2
    stereo: CpuStereoOptions = field(default_factory=CpuStereoOptions)
    fusion: FusionOptions = field(default_factory=FusionOptions)


def _train_only_model(model_dir: Path, train: set[str], out_dir: Path) -> Path:
    """A copy of the model without the query images (strict mode)."""
    rec = pycolmap.Reconstruction(str(model_dir))
    for image in list(rec.images.values()):
        if image.name not in train and image.has_pose:
            rec.deregister_frame(image.frame_id)
    out_dir.mkdir(parents=True, exist_ok=True)
    rec.write(str(out_dir))
    return out_dir


def reconstruct_dense(
    *,
    model_dir: Path,
    image_dir: Path,
    train: set[str],
    workspace: Path,
    fused: Path,
    options: DenseOptions,
) -> dict[str, Any]:
    """MVS on the aligned sparse model: writes ``fused`` (PLY) and ``fused.vis``.

    ``workspace`` keeps the undistorted images and the depth/normal maps, so a killed run
    resumes without recomputing the maps it already wrote.
    """
    model_dir, workspace = Path(model_dir), Path(workspace)
    t0 = time.perf_counter()
    source_model = model_dir
    if options.mode == "strict":
        source_model = _train_only_model(model_dir, train, workspace.parent / "train_model")
    elif options.mode != "paper":
        raise ValueError(f"Unknown dense mode: {options.mode!r}")
    if not (workspace / "sparse").is_dir():
        tmp = workspace.with_name(workspace.name + ".partial")
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.parent.mkdir(parents=True, exist_ok=True)
        undistort = pycolmap.UndistortCameraOptions()
        undistort.max_image_size = options.max_image_size
        pycolmap.undistort_images(
            output_path=str(tmp),
            input_path=str(source_model),
            image_path=str(image_dir),
            undistort_options=undistort,
            num_threads=options.num_threads,
        )
        if workspace.exists():
            shutil.rmtree(workspace)
        tmp.rename(workspace)
    t1 = time.perf_counter()
    processed = run_stereo(workspace, options.stereo, backend=options.backend)
    backend = "cuda" if processed is None else "cpu"  # run_stereo returns None for CUDA
    t2 = time.perf_counter()
    fuse(workspace, Path(fused), options.fusion.to_pycolmap(options.num_threads))
    # fused.ply.vis indexes the workspace model's registered images: keep their names
    ws_model = pycolmap.Reconstruction(str(workspace / "sparse"))
    order = [ws_model.image(i).name for i in ws_model.reg_image_ids()]
    write_text(Path(f"{fused}.images.txt"), "".join(f"{n}\n" for n in order))
    t3 = time.perf_counter()
    with open(f"{fused}.vis", "rb") as f:  # the .vis header is the point count
        n_points = int(np.frombuffer(f.read(8), "<u8")[0])
    report = {
        "backend": backend,
        "mode": options.mode,
        "fused_points": n_points,
        "seconds": {"undistort": t1 - t0, "stereo": t2 - t1, "fusion": t3 - t2},
    }
    logger.info(
        "dense: %d fused points (%s backend, %s mode); stereo %.1f s",
        n_points,
        backend,
        options.mode,
        t2 - t1,
    )
    return report


@dataclass(kw_only=True)
class MapOptions:
    """Options of :func:`build_map` (statistical outlier removal)."""

    sor_neighbors: int = 20  # k of the mean neighbour distance
    sor_std_ratio: float = 2.0  # drop points beyond mean + std_ratio * std


def build_map(
    *,
    cloud_path: Path,
    out: Path,
    options: MapOptions,
    train: set[str] | None = None,
) -> dict[str, Any]:
    """``map.ply`` from a fused MVS cloud (dropping points no train image made, then SOR) or
    from a scanner's cloud (SOR only; pass no ``train``). Writes ``out``, returns counts.

    A fused cloud comes with ``fused.ply.vis`` and ``fused.ply.images.txt`` (the image names
    the visibility indices refer to), both written by :func:`reconstruct_dense`."""
    cloud = read_point_cloud(Path(cloud_path))
    report: dict[str, Any] = {"source": str(cloud_path), "input_points": len(cloud)}
    if train is not None:
        order = Path(f"{cloud_path}.images.txt").read_text().split("\n")[:-1]
        visibility = [
            [order[int(k)] for k in idx] for idx in read_visibility(Path(f"{cloud_path}.vis"))
        ]
        cloud, keep = keep_train_supported(cloud, visibility, train)
        report["query_only_removed"] = int((~keep).sum())
    if len(cloud) < options.sor_neighbors + 1:
        raise ValueError(
            f"map: only {len(cloud)} points left before outlier removal in {cloud_path}"
        )
    cloud, keep = statistical_outlier_removal(
        cloud, nb_neighbors=options.sor_neighbors, std_ratio=options.sor_std_ratio
    )
    report["sor_removed"] = int((~keep).sum())
    if len(cloud) == 0:
        raise ValueError(f"map: the cloud from {cloud_path} is empty after outlier removal")
    report["points"] = len(cloud)
    report["median_spacing"] = median_spacing(cloud.points)
    report["bounding_box"] = [cloud.points.min(axis=0).tolist(), cloud.points.max(axis=0).tolist()]
    write_ply(Path(out), cloud)
    logger.info(
        "map: %d points (median spacing %.4g) -> %s", len(cloud), report["median_spacing"], out
    )
    return report


def scanner_cloud(dataset_json: Path) -> Path:
    """The normalised dataset's ``scanner.ply``; a clear error where the dataset has none."""
    import json

    meta = json.loads(Path(dataset_json).read_text())
    path = Path(dataset_json).parent / "scanner.ply"
    if not meta.get("files", {}).get("scanner") or not path.is_file():
        raise FileNotFoundError(
            f"Dataset {meta.get('name')!r} has no scanner point cloud ({path}); give one with "
            "`scanner:` in its entry, or use dense.map_source mvs"
        )
    return path


def dense_options(params: Mapping[str, Any], *, threads: int) -> DenseOptions:
    """DenseOptions from a dataset's validated ``params`` (section dense)."""
    d = params["dense"]
    return DenseOptions(
        backend=d["backend"],
        mode=d["mode"],
        max_image_size=d["max_image_size"],
        num_threads=threads,
        stereo=CpuStereoOptions(**d["stereo"], num_threads=threads),
        fusion=FusionOptions(**d["fusion"]),
    )


def map_options(params: Mapping[str, Any]) -> MapOptions:
    """MapOptions from a dataset's validated ``params`` (section dense)."""
    d = params["dense"]
    return MapOptions(sor_neighbors=d["sor_neighbors"], sor_std_ratio=d["sor_std_ratio"])


def write_report(path: Path, report: dict[str, Any]) -> Path:
    """Write a stage report as JSON (numpy scalars converted)."""

    def plain(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [plain(x) for x in v]
        if isinstance(v, np.generic):
            return v.item()
        return v

    return write_json(path, plain(report))


__all__ = [
    "DenseOptions",
    "FusionOptions",
    "MapOptions",
    "PointCloud",
    "build_map",
    "reconstruct_dense",
    "write_report",
]
