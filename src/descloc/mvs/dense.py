"""The dense reconstruction: undistortion into a workspace stamped with its inputs,
multi-view stereo (COLMAP's CUDA PatchMatch or our CPU backend) and COLMAP's stereo fusion.
The map built from the fused cloud (or a scanner's) is :mod:`descloc.pointcloud.map_cloud`."""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pycolmap

from descloc.errors import MissingInputError
from descloc.mvs.backend import run_stereo
from descloc.mvs.cuda import cuda_available, uses_cuda
from descloc.mvs.fusion import fuse
from descloc.mvs.options import CpuStereoOptions
from descloc.utils.io import write_json, write_text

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
    deterministic: bool = False  # fuse on one thread: the same cloud bit for bit
    stereo: CpuStereoOptions = field(default_factory=CpuStereoOptions)
    fusion: FusionOptions = field(default_factory=FusionOptions)

    @property
    def fusion_threads(self) -> int:
        return 1 if self.deterministic else self.num_threads


def _train_only_model(model_dir: Path, train: set[str], out_dir: Path) -> Path:
    """A copy of the model without the query images (strict mode)."""
    rec = pycolmap.Reconstruction(str(model_dir))
    for image in list(rec.images.values()):
        if image.name not in train and image.has_pose:
            rec.deregister_frame(image.frame_id)
    if out_dir.exists():
        shutil.rmtree(out_dir)
    out_dir.mkdir(parents=True)
    rec.write(str(out_dir))
    return out_dir


WORKSPACE_STAMP = "descloc_workspace.json"  # in the workspace: what it was made from
STEREO_STAMP = "descloc_stereo.json"  # in workspace/stereo: how its maps were made


def _sha256_files(paths: list[Path], base: Path) -> str:
    """One SHA-256 over the names (relative to ``base``) and contents of ``paths``."""
    sha = hashlib.sha256()
    for p in paths:
        sha.update(p.relative_to(base).as_posix().encode() + b"\0")
        with open(p, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                sha.update(block)
        sha.update(b"\0")
    return sha.hexdigest()


def workspace_fingerprint(
    source_model: Path, image_dir: Path, options: DenseOptions
) -> dict[str, Any]:
    """What an undistorted workspace is made from: the (train-only, in strict mode) model's
    files, the contents of the images it registers, the image size and COLMAP's version."""
    source_model, image_dir = Path(source_model), Path(image_dir)
    rec = pycolmap.Reconstruction(str(source_model))
    names = sorted(im.name for im in rec.images.values() if im.has_pose)
    missing = [n for n in names if not (image_dir / n).is_file()]
    if missing:
        raise MissingInputError(f"No image at {image_dir / missing[0]} (registered in the model)")
    return {
        "model": _sha256_files(
            sorted(p for p in source_model.iterdir() if p.is_file()), source_model
        ),
        "images": _sha256_files([image_dir / n for n in names], image_dir),
        "registered_images": len(names),
        "mode": options.mode,
        "max_image_size": options.max_image_size,
        "pycolmap": pycolmap.__version__,
    }


def _read_stamp(path: Path) -> dict[str, Any] | None:
    try:
        stamp: dict[str, Any] = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return stamp


def prepare_workspace(
    source_model: Path, image_dir: Path, workspace: Path, options: DenseOptions
) -> tuple[dict[str, Any], bool]:
    """The undistorted workspace of ``source_model``: reused where its stamp says it was made
    from the same inputs, else rebuilt (undistortion into a temporary folder, stamped, renamed
    into place). Returns the fingerprint and whether the workspace was reused."""
    fingerprint = workspace_fingerprint(source_model, image_dir, options)
    tmp = workspace.with_name(workspace.name + ".partial")
    if tmp.exists():  # a killed rebuild's undistorted images, whether or not we rebuild
        shutil.rmtree(tmp)
    if _read_stamp(workspace / WORKSPACE_STAMP) == fingerprint and (workspace / "sparse").is_dir():
        logger.info("dense: reusing the workspace %s (same model, images and settings)", workspace)
        return fingerprint, True
    if workspace.exists():
        logger.info("dense: the workspace %s was made from other inputs; rebuilding it", workspace)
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
    write_json(tmp / WORKSPACE_STAMP, fingerprint)
    if workspace.exists():
        shutil.rmtree(workspace)
    tmp.rename(workspace)
    return fingerprint, False


def _stereo_stamp(fingerprint: dict[str, Any], options: DenseOptions) -> dict[str, Any]:
    cuda = uses_cuda(options.backend, cuda_available())
    stereo = asdict(options.stereo)
    for key in ("num_threads", "cache_mb"):  # how fast, not what: the maps do not depend on them
        stereo.pop(key)
    stamp = {"workspace": fingerprint, "backend": "cuda" if cuda else "cpu", "stereo": stereo}
    return json.loads(json.dumps(stamp))  # as read back from disk (tuples become lists)


def _clear_maps(workspace: Path) -> None:
    for sub in ("depth_maps", "normal_maps", "consistency_graphs"):
        d = workspace / "stereo" / sub
        if d.is_dir():
            shutil.rmtree(d)
            d.mkdir()


def reconstruct_dense(
    *,
    model_dir: Path,
    image_dir: Path,
    train: set[str],
    workspace: Path,
    fused: Path,
    options: DenseOptions,
) -> dict[str, Any]:
    """MVS on the aligned sparse model: writes ``fused`` (PLY), ``fused.vis`` and
    ``fused.images.txt`` (the image names the visibility indices refer to).

    ``workspace`` keeps the undistorted images and the depth/normal maps between runs, and
    belongs to its inputs: a stamp in it records the model's and the images' contents, the
    mode and the image size (rebuilt when any differs), and one in ``stereo/`` the stereo
    backend and options (maps cleared when they differ). A killed run resumes: the CPU
    backend keeps the photometric maps it already wrote for the same stamp.
    """
    model_dir, workspace = Path(model_dir), Path(workspace)
    t0 = time.perf_counter()
    source_model = model_dir
    if options.mode == "strict":
        source_model = _train_only_model(model_dir, train, workspace.parent / "train_model")
    elif options.mode != "paper":
        raise ValueError(f"Unknown dense mode: {options.mode!r}")
    fingerprint, reused = prepare_workspace(source_model, Path(image_dir), workspace, options)
    t1 = time.perf_counter()
    stamp_path = workspace / "stereo" / STEREO_STAMP
    want = _stereo_stamp(fingerprint, options)
    old = _read_stamp(stamp_path)
    same = old is not None and {k: v for k, v in old.items() if k != "complete"} == want
    complete = same and old is not None and bool(old.get("complete"))
    if complete:
        logger.info("dense: the depth maps in %s are complete for these inputs", workspace)
        backend = want["backend"]
    else:
        if not same:
            _clear_maps(workspace)
            write_json(stamp_path, {**want, "complete": False})
        processed = run_stereo(workspace, options.stereo, backend=options.backend, resume=same)
        backend = "cuda" if processed is None else "cpu"  # run_stereo returns None for CUDA
        write_json(stamp_path, {**want, "complete": True})
    t2 = time.perf_counter()
    fuse(workspace, Path(fused), options.fusion.to_pycolmap(options.fusion_threads))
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
        "max_image_size": options.max_image_size,
        "images": len(order),
        "fused_points": n_points,
        "workspace": "reused" if reused else "built",
        "maps": "complete" if complete else ("resumed" if same else "new"),
        "seconds": {"undistort": t1 - t0, "stereo": t2 - t1, "fusion": t3 - t2},
    }
    logger.info(
        "dense: %d fused points from %d images (%s backend, %s mode); stereo %.1f s",
        n_points,
        len(order),
        backend,
        options.mode,
        t2 - t1,
    )
    return report


def dense_options(params: Mapping[str, Any], *, threads: int) -> DenseOptions:
    """DenseOptions from a dataset's validated ``params`` (section dense and the switch
    deterministic)."""
    d = params["dense"]
    return DenseOptions(
        backend=d["backend"],
        mode=d["mode"],
        max_image_size=d["max_image_size"],
        num_threads=threads,
        deterministic=bool(params["deterministic"]),
        stereo=CpuStereoOptions(**d["stereo"], num_threads=threads),
        fusion=FusionOptions(**d["fusion"]),
    )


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
    "reconstruct_dense",
    "write_report",
]
