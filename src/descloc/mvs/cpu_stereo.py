"""A CPU multi-view stereo backend that writes COLMAP's dense maps: its options and the run
over a workspace's images.

COLMAP's dense pipeline is undistort -> PatchMatch stereo -> stereo fusion. pycolmap's
PatchMatch needs CUDA; :func:`run_cpu_stereo` replaces it on the CPU and writes the same files
(``stereo/depth_maps/NAME.{photometric,geometric}.bin`` and ``stereo/normal_maps/...``) into an
undistorted workspace, so :func:`descloc.mvs.fusion.fuse` (``pycolmap.stereo_fusion``) can run
on them unchanged; :func:`descloc.mvs.backend.run_stereo` chooses between it and CUDA.

Algorithm, per reference image (vectorised numpy/OpenCV, images processed in parallel), one
module per step:

1. Source views (:mod:`descloc.mvs.views`): the images sharing the most sparse points with
   the reference whose 75th percentile triangulation angle over those points is at least
   ``min_triangulation_angle_deg`` (COLMAP's own ``__auto__`` rule). Depth range: percentiles
   of the depths of the sparse points the image observes, widened by ``depth_margin``.
2. Plane sweep (:mod:`descloc.mvs.sweep`) at ``coarse_scale`` over several plane *directions*
   (Gallup et al. 2007): the fronto-parallel one plus the scene's dominant planes (ground,
   facades) found from the sparse points' local normals, so slanted planes seen at grazing
   angles get exact window warps. Each plane induces one homography per source
   (``cv2.warpPerspective``); photo-consistency (:mod:`descloc.mvs.ncc`) is the windowed NCC
   (``cv2.boxFilter`` sums) per source, aggregated as the mean of the best ``top_k`` sources
   (robust to occlusion); planes are sampled uniformly in inverse distance, the winner refined
   by a parabola through its neighbours' scores.
3. PatchMatch (:mod:`descloc.mvs.patchmatch`) at full resolution, a vectorised PatchMatch on
   per-pixel planes: candidate plane fields (neighbours' planes propagated from a few pixels
   away, depth and normal perturbations of decreasing size) are scored with per-pixel source
   coordinates (``cv2.remap``) and the same robust NCC; each pixel keeps the best.
4. Photometric filter (``ncc_threshold``, reference texture; :mod:`descloc.mvs.photometric`),
   then the maps are written in COLMAP's convention (below); then a geometric filter
   (:mod:`descloc.mvs.geometric`): a depth survives if its forward-backward reprojection
   through at least ``geom_consistency_views`` source depth maps closes within
   ``geom_max_reproj_px`` and ``geom_max_rel_depth_diff``.

Pixel convention. COLMAP's MVS (PatchMatch and fusion) back-projects pixel (row, col) of a map
along the ray through image coordinate (col, row), not through the pixel centre
(col + 0.5, row + 0.5) of COLMAP's SfM convention. Internally the backend works with true pixel
centres; the written depth at (row, col) is the depth of that pixel's estimated plane along
the ray fusion will use, so fused points lie on the estimated surfaces without a half-pixel
bias. Normals are unit vectors in the camera frame pointing towards the camera, as COLMAP
writes them.
"""

from __future__ import annotations

import logging
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np
import pycolmap
from numpy.typing import NDArray
from tqdm import tqdm

from descloc.mvs.colmap_io import read_array, write_array
from descloc.mvs.geometric import geometric_filter
from descloc.mvs.options import CpuStereoOptions
from descloc.mvs.photometric import photometric_maps
from descloc.mvs.views import ImageCache, read_patch_match_cfg, sparse_info, workspace_views

logger = logging.getLogger(__name__)

F32 = NDArray[np.float32]


def _map_paths(workspace: Path, name: str, kind: str) -> tuple[Path, Path]:
    stereo = workspace / "stereo"
    return (
        stereo / "depth_maps" / f"{name}.{kind}.bin",
        stereo / "normal_maps" / f"{name}.{kind}.bin",
    )


def run_cpu_stereo(
    workspace: Path,
    options: CpuStereoOptions,
    *,
    image_names: list[str] | None = None,
    resume: bool = False,
) -> list[str]:
    """Depth and normal maps for the images of an undistorted COLMAP workspace
    (``workspace/{images,sparse,stereo}``); writes ``stereo/{depth,normal}_maps/NAME.
    {photometric,geometric}.bin``. Processes ``image_names`` (default: the images listed in
    ``stereo/patch-match.cfg``, else all registered images); returns the names processed.

    Source views are chosen from the sparse model unless ``patch-match.cfg`` names them
    explicitly (``__auto__``/``__all__`` lines mean: choose). The geometric filter of an image
    uses its sources' photometric maps from this run or, for sources not processed now, from
    disk where they exist. Images without sparse points or sources get empty (all-zero) maps.

    With ``resume``, an image whose photometric depth and normal maps are already on disk is
    not matched again (each map is written atomically, so one that exists is whole; the caller
    makes sure they were made from this workspace with these options); the geometric filter
    always runs for every image.

    Long: the stage's driver: the workspace read, each image's source views, matching and
    writing in order, then the geometric filter over all of them; the work itself is the
    functions it calls.
    """
    workspace = Path(workspace)
    t_start = time.perf_counter()
    rec = pycolmap.Reconstruction(str(workspace / "sparse"))
    views = workspace_views(rec)
    by_name = {v.name: v for v in views}
    cfg = read_patch_match_cfg(workspace)
    if image_names is None:
        image_names = [n for n in cfg if n in by_name] if cfg else [v.name for v in views]
    missing = [n for n in image_names if n not in by_name]
    if missing:
        raise KeyError(f"Images not registered in {workspace / 'sparse'}: {missing[:5]}")
    info = sparse_info(rec, views, options)
    for name, explicit in cfg.items():
        if explicit and name in by_name:
            info.sources[by_name[name].index] = [
                by_name[s].index for s in explicit if s in by_name
            ][: options.num_source_images]
    cache = ImageCache(workspace / "images", options.cache_mb * 2**20)
    prev_cv_threads = cv2.getNumThreads()
    workers = max(1, int(options.num_threads))
    cv2.setNumThreads(1 if workers > 1 else prev_cv_threads)

    def photometric(name: str) -> tuple[str, dict[str, float]]:
        dpath, npath = _map_paths(workspace, name, "photometric")
        if resume and dpath.is_file() and npath.is_file():
            return name, {"valid": float((read_array(dpath) > 0).mean()), "resumed": 1.0}
        v = by_name[name]
        srcs = [views[j] for j in info.sources[v.index]]
        z_range = info.depth_range[v.index]
        if z_range is None or not srcs:
            logger.warning(
                "%s: %s; writing empty maps",
                name,
                "no sparse points" if z_range is None else "no source images",
            )
            depth = np.zeros((v.height, v.width), np.float32)
            normals = np.zeros((v.height, v.width, 3), np.float32)
            timing: dict[str, float] = {}
        else:
            depth, normals, timing = photometric_maps(
                v, srcs, z_range, info.planes[v.index], cache, options
            )
        write_array(dpath, depth)
        write_array(npath, normals)
        timing["valid"] = float((depth > 0).mean())
        return name, timing

    depth_cache: dict[str, F32] = {}

    def load_depth(name: str) -> F32 | None:
        if name not in depth_cache:
            path = _map_paths(workspace, name, "photometric")[0]
            depth_cache[name] = read_array(path) if path.is_file() else None
        return depth_cache[name]

    def geometric(name: str) -> tuple[str, float]:
        v = by_name[name]
        dpath, npath = _map_paths(workspace, name, "photometric")
        depth, normals = read_array(dpath), read_array(npath)
        neighbours = []
        for j in info.sources[v.index]:
            sd = load_depth(views[j].name)
            if sd is not None:
                neighbours.append((views[j], sd))
        depth, normals = geometric_filter(v, depth, normals, neighbours, options)
        gd, gn = _map_paths(workspace, name, "geometric")
        write_array(gd, depth)
        write_array(gn, normals)
        return name, float((depth > 0).mean())

    try:
        stats: dict[str, dict[str, float]] = {}
        with ThreadPoolExecutor(max_workers=workers) as pool:
            for name, timing in tqdm(
                pool.map(photometric, image_names),
                total=len(image_names),
                desc="cpu stereo",
                unit="image",
            ):
                stats[name] = timing
            # preload the neighbour maps serially (the dict is not locked), then filter
            for name in image_names:
                for j in info.sources[by_name[name].index]:
                    load_depth(views[j].name)
            for name, frac in tqdm(
                pool.map(geometric, image_names),
                total=len(image_names),
                desc="geometric filter",
                unit="image",
            ):
                stats[name]["geometric_valid"] = frac
    finally:
        cv2.setNumThreads(prev_cv_threads)
    if not options.write_photometric:
        for name in image_names:
            for p in _map_paths(workspace, name, "photometric"):
                p.unlink(missing_ok=True)
    elapsed = time.perf_counter() - t_start
    if stats:
        logger.info(
            "cpu stereo: %d images (%d resumed from disk) in %.1f s (%.2f s/image); valid "
            "pixels photometric %.1f%%, geometric %.1f%%",
            len(image_names),
            sum(int(s.get("resumed", 0)) for s in stats.values()),
            elapsed,
            elapsed / len(image_names),
            100 * np.mean([s["valid"] for s in stats.values()]),
            100 * np.mean([s["geometric_valid"] for s in stats.values()]),
        )
    return list(image_names)
