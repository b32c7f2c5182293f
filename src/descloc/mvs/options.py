"""The CPU stereo's options (:func:`descloc.mvs.cpu_stereo.run_cpu_stereo`), in a module of
their own: every stage of the stereo reads them (views, sweep, refinement, the photometric
and geometric passes), and the stereo imports those stages."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(kw_only=True)
class CpuStereoOptions:
    """Options of :func:`run_cpu_stereo`."""

    num_source_images: int = 6  # source views per reference image, from sparse co-visibility
    num_depths: int = 128  # most plane hypotheses per sweep direction (inverse-depth sampling)
    window_radius: int = 5  # NCC window radius at full resolution (refinement)
    coarse_window_radius: int = 4  # NCC window radius of the coarse plane sweep
    coarse_scale: float = 0.5  # image scale of the plane sweep (1 = full resolution)
    sweep_step_px: float = 0.75  # largest image motion between two hypotheses (coarse pixels)
    sweep_exact_ncc: bool = True  # exact NCC in the sweep (False: pre-normalised images, faster)
    top_k: int = 3  # photo-consistency = mean NCC of the best top_k source views
    min_triangulation_angle_deg: float = 1.0  # source views need this 75th-pct. angle
    max_incidence_deg: float = 86.0  # planes seen more obliquely than this are not tried
    ncc_threshold: float = 0.45  # photometric acceptance of the aggregated NCC
    min_texture_std: float = 0.008  # reference windows with less grey std (0..1) are rejected
    normal_window_radius: int = 5  # output normals from plane fits to the depth map (0: off)
    patch_match_iterations: int = 2  # full-resolution PatchMatch rounds (mvs/patchmatch.py)
    max_plane_directions: int = 3  # dominant scene plane directions swept besides fronto-parallel
    geom_consistency_views: int = 2  # a depth survives if consistent with this many neighbours
    geom_max_reproj_px: float = 1.0  # forward-backward reprojection error bound (pixels)
    geom_max_rel_depth_diff: float = 0.01  # relative depth difference bound
    depth_percentiles: tuple[float, float] = (1.0, 99.0)  # sparse-point depth range ...
    depth_margin: float = 0.25  # ... widened by this fraction on either side (as COLMAP)
    write_photometric: bool = True  # keep the *.photometric.bin maps (the filter's input)
    num_threads: int = 2  # reference images processed in parallel (threads)
    cache_mb: float = 1024.0  # decoded-image cache size
