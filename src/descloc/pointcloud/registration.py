"""Similarity registration of one point cloud to another by open3d: a reconstruction's MVS cloud
(COLMAP's arbitrary frame and units) to a laser scan (metres).

The scale is not known, and FPFH features are not scale invariant, so the scale comes first:
a starting value from the ratio of the clouds' robust extents, then a search over scales
around it (``scale_range``, log-spaced). At each scale the source is scaled, both clouds are
voxel-downsampled at a voxel size taken from the scan, and open3d's FPFH + RANSAC global
registration (point-to-point with scaling) proposes a similarity, which open3d's ICP (point to
point, with scaling) tightens. The hypothesis whose ICP covers most of the source wins; a
final ICP at a finer voxel, with scaling, then point-to-plane, gives the transform.

A poor or ambiguous result is refused (:class:`RegistrationError`), never returned: too
little of the source lies on the scan (``min_fitness``), the residual is too large for the
voxel (``max_rmse_voxels``), or a second, different hypothesis covers nearly as much
(``max_ambiguity``). Where the automatic search fails, an initial guess or a few
corresponding points (``initial``) replace it and only the ICP runs.

open3d runs on ``threads`` CPU threads (TBB, ``open3d.utility.set_max_threads``);
on several its RANSAC is not repeatable even with the seed (every thread draws from one
shared generator), on one the result is the same bit for bit.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]


class RegistrationError(ValueError):
    """The clouds could not be registered well enough; the message says which check failed,
    ``report`` holds what was measured (None before any hypothesis)."""

    def __init__(self, message: str, report: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.report = report


@dataclass(kw_only=True)
class RegistrationOptions:
    """Options of :func:`register_similarity` (the config section ``align``, keys ``scan_*``)."""

    voxel_rel: float = 0.02  # voxel for the global search, share of the scan's robust extent
    scale_range: float = 2.0  # scales searched: starting scale / range .. * range
    scale_steps: int = 9  # ... this many, log-spaced
    ransac_iterations: int = 100_000
    ransac_confidence: float = 0.999
    min_fitness: float = 0.2  # share of the source within half a voxel of the scan after ICP
    min_overlap: float = 0.05  # share of the scan within the final threshold of the model cloud
    max_rmse_voxels: float = 1.5  # inlier RMSE at the final voxel, in final voxels
    max_ambiguity: float = 0.9  # a second hypothesis this close in fitness, elsewhere: refuse
    distinct_voxels: float = 5.0  # ... "elsewhere": source points moved by more than this
    final_voxel_rel: float = 0.125  # final ICP voxel, share of the search voxel
    max_points: int = 200_000  # each cloud is randomly thinned to this before anything else
    seed: int = 0
    # open3d's CPU threads during the call (0: leave open3d's setting, by default every core);
    # 1 gives the same result bit for bit every time (on several RANSAC is not repeatable)
    threads: int = 0
    # a user's start, replacing the search: {"scale", "rotation_wxyz", "translation"} of
    # scan_from_model, or {"model_points": [[x, y, z], ...], "scan_points": [...]} (>= 3)
    initial: dict[str, Any] | None = field(default=None)


@dataclass
class Registration:
    """``scan_from_model``: x_scan = scale * R @ x_model + t, with its quality."""

    scale: float
    rotation: Array  # (3, 3)
    translation: Array  # (3,)
    fitness: float  # share of the (thinned) source within the final threshold of the scan
    inlier_rmse: float  # RMSE of those inliers, scan units
    overlap: float  # share of the (thinned) scan within the threshold of the aligned source
    threshold: float  # the final inlier distance, scan units
    report: dict[str, Any]

    def apply(self, points: NDArray[np.floating]) -> Array:
        scaled = self.scale * np.asarray(points, dtype=np.float64)
        return scaled @ self.rotation.T + self.translation


def _robust_extent(points: Array) -> float:
    """RMS distance to the median point, over the central 90% of points (outliers cut)."""
    d = np.linalg.norm(points - np.median(points, axis=0), axis=1)
    d = d[d <= np.quantile(d, 0.9)]
    return float(np.sqrt(np.mean(d**2)))


def _thin(points: Array, n: int, rng: np.random.Generator) -> Array:
    if len(points) <= n:
        return points
    return points[np.sort(rng.choice(len(points), size=n, replace=False))]


def _cloud(points: Array) -> Any:
    import open3d as o3d

    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=np.float64))
    return pc


def _features(pc: Any, voxel: float) -> tuple[Any, Any]:
    import open3d as o3d

    down = pc.voxel_down_sample(voxel)
    down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
    fpfh = o3d.pipelines.registration.compute_fpfh_feature(
        down, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100)
    )
    return down, fpfh


def _similarity(T: NDArray[np.floating]) -> tuple[float, Array, Array]:
    """(scale, R, t) of a 4x4 similarity matrix."""
    A = np.asarray(T, dtype=np.float64)[:3, :3]
    s = float(np.cbrt(np.linalg.det(A)))
    return s, A / s, np.asarray(T, dtype=np.float64)[:3, 3].copy()


def _moved(points: NDArray[np.floating], T: NDArray[np.floating]) -> Array:
    """``points`` (N, 3) under the 4x4 similarity ``T``."""
    T = np.asarray(T, dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]


def _matrix(scale: float, R: NDArray[np.floating], t: NDArray[np.floating]) -> Array:
    T = np.eye(4)
    T[:3, :3] = scale * np.asarray(R, dtype=np.float64)
    T[:3, 3] = t
    return T


def _icp_scaled(src: Any, tgt: Any, T: Array, thresholds: list[float]) -> Any:
    import open3d as o3d

    reg = o3d.pipelines.registration
    est = reg.TransformationEstimationPointToPoint(with_scaling=True)
    result = None
    for th in thresholds:
        result = reg.registration_icp(
            src, tgt, th, T, est, reg.ICPConvergenceCriteria(max_iteration=60)
        )
        T = np.asarray(result.transformation)
    return result


def _initial_transform(initial: dict[str, Any]) -> Array:
    """The user's start as a 4x4 scan_from_model."""
    if "model_points" in initial or "scan_points" in initial:
        import pycolmap

        src = np.asarray(initial.get("model_points", []), dtype=np.float64)
        tgt = np.asarray(initial.get("scan_points", []), dtype=np.float64)
        if src.ndim != 2 or src.shape[1:] != (3,) or src.shape != tgt.shape or len(src) < 3:
            raise RegistrationError(
                "align.scan_initial: model_points and scan_points must be equally long lists "
                f"of at least 3 [x, y, z] points (got {src.shape} and {tgt.shape})"
            )
        if not (np.isfinite(src).all() and np.isfinite(tgt).all()):
            raise RegistrationError("align.scan_initial: a corresponding point is not finite")
        sim = pycolmap.estimate_sim3d(src, tgt)
        if sim is None:
            raise RegistrationError("align.scan_initial: the corresponding points are degenerate")
        return _matrix(sim.scale, sim.rotation.matrix(), sim.translation)
    try:
        scale = float(initial["scale"])
        w, x, y, z = (float(v) for v in initial["rotation_wxyz"])
        t = np.asarray(initial["translation"], dtype=np.float64).reshape(3)
    except (KeyError, TypeError, ValueError) as e:
        raise RegistrationError(
            "align.scan_initial needs scale, rotation_wxyz and translation, or model_points "
            f"and scan_points ({e})"
        ) from None
    q = np.array([x, y, z, w])
    if not (np.isfinite(q).all() and np.isfinite(t).all() and np.isfinite(scale) and scale > 0):
        raise RegistrationError("align.scan_initial: scale must be positive, all numbers finite")
    from scipy.spatial.transform import Rotation

    return _matrix(scale, Rotation.from_quat(q / np.linalg.norm(q)).as_matrix(), t)


@contextmanager
def _open3d_threads(threads: int) -> Iterator[None]:
    """open3d on at most ``threads`` CPU threads inside (0: as it is), its limit restored
    after (the limit is process-wide)."""
    import open3d as o3d

    if threads <= 0:
        yield
        return
    before = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(int(threads))
    try:
        yield
    finally:
        o3d.utility.set_max_threads(before)


def registration_options(
    params: Mapping[str, Any], *, seed: int, threads: int
) -> RegistrationOptions:
    """RegistrationOptions from a dataset's validated ``params`` (section align, its
    ``scan_*`` keys), open3d on ``threads`` CPU threads, on one where the section
    ``deterministic`` says so (on several its RANSAC is not repeatable with the seed)."""
    align, deterministic = params["align"], bool(params["deterministic"])
    if threads < 1:
        raise ValueError(f"align_scan: threads must be at least 1 (got {threads})")
    return RegistrationOptions(
        voxel_rel=float(align["scan_voxel_rel"]),
        scale_range=float(align["scan_scale_range"]),
        scale_steps=int(align["scan_scale_steps"]),
        ransac_iterations=int(align["scan_ransac_iterations"]),
        min_fitness=float(align["scan_min_fitness"]),
        min_overlap=float(align["scan_min_overlap"]),
        max_ambiguity=float(align["scan_max_ambiguity"]),
        final_voxel_rel=float(align["scan_final_voxel_rel"]),
        max_rmse_voxels=float(align["scan_max_rmse_voxels"]),
        max_points=int(align["scan_max_points"]),
        initial=align.get("scan_initial"),
        seed=seed,
        threads=1 if deterministic else int(threads),
    )


def register_similarity(
    source: NDArray[np.floating], target: NDArray[np.floating], options: RegistrationOptions
) -> Registration:
    """The similarity taking ``source`` (N, 3) onto ``target`` (M, 3); raises
    :class:`RegistrationError` when the result fails a check (the message names it)."""
    with _open3d_threads(options.threads):
        return _register(source, target, options)


def _checked(points: NDArray[np.floating], what: str) -> NDArray[np.float64]:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 100:
        raise RegistrationError(f"the {what} has {len(pts)} points; at least 100 needed")
    if not np.isfinite(pts).all():
        raise RegistrationError(f"the {what} has non-finite coordinates")
    return pts


def _register(
    source: NDArray[np.floating], target: NDArray[np.floating], options: RegistrationOptions
) -> Registration:
    import open3d as o3d

    src_all, tgt_all = _checked(source, "model cloud"), _checked(target, "scan")
    reg = o3d.pipelines.registration
    rng = np.random.default_rng(options.seed)
    src = _thin(src_all, options.max_points, rng)
    tgt = _thin(tgt_all, options.max_points, rng)
    extent = _robust_extent(tgt)
    voxel = options.voxel_rel * extent
    fine = options.final_voxel_rel * voxel
    o3d.utility.random.seed(options.seed)
    tgt_pc = _cloud(tgt)
    tgt_down, tgt_fpfh = _features(tgt_pc, voxel)
    s0 = extent / _robust_extent(src)  # the starting scale, scan units per model unit
    src_pc = _cloud(src)
    src_down_unit = src_pc.voxel_down_sample(0.5 * voxel / s0)  # half a voxel once scaled
    tgt_fine = tgt_pc.voxel_down_sample(fine)  # scores and the final ICP: the scan's detail
    hypotheses = _hypotheses(src, src_down_unit, tgt_down, tgt_fpfh, s0, voxel, options)
    best, rival = _ranked(hypotheses, src_down_unit, tgt_fine, voxel, options)
    scale, R, t = _final_icp(src_pc, tgt_fine, np.asarray(best["icp"].transformation), voxel, fine)
    threshold = 2 * fine
    eval_src = _cloud(src @ (scale * R).T + t)  # every thinned point, not the voxel grid
    fit = reg.evaluate_registration(eval_src, tgt_pc, threshold)
    back = reg.evaluate_registration(tgt_pc, eval_src, threshold)
    report: dict[str, Any] = {
        "scale": scale,
        "starting_scale": s0,
        "voxel": voxel,
        "final_voxel": fine,
        "threshold": threshold,
        "fitness": float(fit.fitness),
        "inlier_rmse": float(fit.inlier_rmse),
        "overlap": float(back.fitness),
        "source_points": len(src_all),
        "scan_points": len(tgt_all),
        "start": best["start"],
        "threads": o3d.utility.get_max_threads(),
        "hypotheses": [
            {
                "scale_tried": float(h["scale_tried"]),
                "scale": _similarity(h["icp"].transformation)[0],
                "fitness": h["fitness"],
                "overlap": h["overlap"],
                "score": h["score"],
                "inlier_rmse": float(h["icp"].inlier_rmse),
            }
            for h in hypotheses
        ],
        "rival_score": None if rival is None else rival["score"],
    }
    final = float(reg.evaluate_registration(eval_src, tgt_fine, 0.5 * voxel).fitness)
    report["fitness_half_voxel"] = final
    report["problems"] = problems = _problems(best, rival, fit, back, final, report, options)
    out = Registration(
        scale=scale, rotation=R, translation=t, fitness=float(fit.fitness),
        inlier_rmse=float(fit.inlier_rmse), overlap=float(back.fitness),
        threshold=threshold, report=report,
    )  # fmt: skip
    if problems:
        raise RegistrationError("; ".join(problems), report)
    return out


def _hypotheses(
    src: NDArray[np.float64],
    src_down_unit: Any,
    tgt_down: Any,
    tgt_fpfh: Any,
    s0: float,
    voxel: float,
    options: RegistrationOptions,
) -> list[dict[str, Any]]:
    """The placements to score, each refined by scaled ICP: from ``options.initial``, or
    from a RANSAC on FPFH features at each scale of the search around ``s0``."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    hypotheses: list[dict[str, Any]] = []
    icp_steps = [3 * voxel, 1.5 * voxel, 0.75 * voxel]
    if options.initial is not None:
        T0 = _initial_transform(options.initial)
        res = _icp_scaled(src_down_unit, tgt_down, T0, icp_steps)
        return [{"start": "initial", "scale_tried": _similarity(T0)[0], "icp": res}]
    n = max(int(options.scale_steps), 1)
    factors = (
        np.exp(np.linspace(-np.log(options.scale_range), np.log(options.scale_range), n))
        if n > 1
        else np.ones(1)
    )
    for f in factors:
        s = float(s0 * f)
        scaled = _cloud(src * s)
        down, fpfh = _features(scaled, voxel)
        if len(down.points) < 10:
            continue
        ransac = reg.registration_ransac_based_on_feature_matching(
            down, tgt_down, fpfh, tgt_fpfh, True, 1.5 * voxel,
            reg.TransformationEstimationPointToPoint(with_scaling=True), 3,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
             reg.CorrespondenceCheckerBasedOnDistance(1.5 * voxel)],
            reg.RANSACConvergenceCriteria(options.ransac_iterations, options.ransac_confidence),
        )  # fmt: skip
        T = np.asarray(ransac.transformation) @ _matrix(s, np.eye(3), np.zeros(3))
        res = _icp_scaled(src_down_unit, tgt_down, T, icp_steps)
        hypotheses.append({"start": "search", "scale_tried": s, "icp": res})
        logger.info(
            "scale %.4g: RANSAC fitness %.3f, after ICP scale %.4g (fitness %.3f, rmse %.3g)",
            s, ransac.fitness, _similarity(res.transformation)[0], res.fitness,
            res.inlier_rmse,
        )  # fmt: skip
    return hypotheses


def _ranked(
    hypotheses: list[dict[str, Any]],
    src_down_unit: Any,
    tgt_fine: Any,
    voxel: float,
    options: RegistrationOptions,
) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """``hypotheses`` scored and sorted, best first, and the best's rival: the next best that
    places the model distinctly elsewhere (None without one). Scored alike, at half a voxel:
    the share of the source on the scan and the share of the scan covered by the source,
    whose product does not reward a source shrunk onto a small patch of the scan (scaled
    ICP's degenerate solution)."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    for h in hypotheses:
        moved = _cloud(_moved(src_down_unit.points, h["icp"].transformation))
        h["fitness"] = float(reg.evaluate_registration(moved, tgt_fine, 0.5 * voxel).fitness)
        h["overlap"] = float(reg.evaluate_registration(tgt_fine, moved, 0.5 * voxel).fitness)
        h["score"] = float(np.sqrt(h["fitness"] * h["overlap"]))
    if not hypotheses:
        raise RegistrationError("no hypothesis: the model cloud is too sparse at the voxel size")
    hypotheses.sort(key=lambda h: -h["score"])
    best = hypotheses[0]
    moved_best = _moved(src_down_unit.points, np.asarray(best["icp"].transformation))
    for h in hypotheses[1:]:
        moved = _moved(src_down_unit.points, h["icp"].transformation)
        if np.median(np.linalg.norm(moved - moved_best, axis=1)) > options.distinct_voxels * voxel:
            return best, h
    return best, None


def _final_icp(
    src_pc: Any, tgt_fine: Any, T_best: NDArray[np.float64], voxel: float, fine: float
) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """The final registration from ``T_best``: at the finer voxel, scaled point-to-point then
    point-to-plane (rigid) ICP; its scale, proper rotation (the determinant's sign stays with
    the scale's cube root) and translation."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    src_fine = src_pc.voxel_down_sample(fine / _similarity(T_best)[0])
    tgt_fine.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=4 * fine, max_nn=30))
    res = _icp_scaled(src_fine, tgt_fine, T_best, [1.5 * voxel, 4 * fine, 2 * fine])
    res = reg.registration_icp(
        src_fine, tgt_fine, 2 * fine, np.asarray(res.transformation),
        reg.TransformationEstimationPointToPlane(), reg.ICPConvergenceCriteria(max_iteration=60),
    )  # fmt: skip
    scale, R, t = _similarity(np.asarray(res.transformation))
    U, _, Vt = np.linalg.svd(R)
    return scale, U @ Vt, t


def _problems(
    best: Mapping[str, Any],
    rival: Mapping[str, Any] | None,
    fit: Any,
    back: Any,
    final: float,
    report: Mapping[str, Any],
    options: RegistrationOptions,
) -> list[str]:
    """Why the registration is refused (none: accepted): too little of the model on the scan
    (before and after the final ICP), too large an RMSE, too little of the scan covered, or a
    rival placement that scores nearly as well."""
    voxel, fine, threshold = report["voxel"], report["final_voxel"], report["threshold"]
    problems = []
    if best["fitness"] < options.min_fitness:
        problems.append(
            f"only {best['fitness']:.0%} of the model cloud lies within "
            f"{0.5 * voxel:.3g} of the scan (at least {options.min_fitness:.0%} needed)"
        )
    if fit.inlier_rmse > options.max_rmse_voxels * fine:
        problems.append(
            f"inlier RMSE {fit.inlier_rmse:.3g} exceeds {options.max_rmse_voxels:g} final "
            f"voxels ({options.max_rmse_voxels * fine:.3g})"
        )
    if final < options.min_fitness:
        problems.append(
            f"after the final ICP only {final:.0%} of the model cloud lies within "
            f"{0.5 * voxel:.3g} of the scan (at least {options.min_fitness:.0%} needed)"
        )
    if back.fitness < options.min_overlap:
        problems.append(
            f"the aligned model cloud covers only {back.fitness:.0%} of the scan within "
            f"{threshold:.3g} (at least {options.min_overlap:.0%} needed)"
        )
    if rival is not None and rival["score"] >= options.max_ambiguity * best["score"]:
        problems.append(
            f"ambiguous: a different placement scores {rival['score']:.2f} against the best "
            f"one's {best['score']:.2f} (model on scan x scan covered, at half a voxel)"
        )
    return problems
