"""Sparse reconstruction (structure from motion) with pycolmap: SIFT, matching, incremental
(or hierarchical) mapping."""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import pycolmap

from descloc.data import Camera
from descloc.errors import InputError, MissingInputError
from descloc.sfm.align import AlignOptions
from descloc.sfm.controller import COLMAP_DIRECT_SOLVER_MAX_IMAGES, incremental_mapping
from descloc.sfm.retrieval import retrieval_pairs, sequential_pairs, write_pairs
from descloc.sfm.sift import SiftOptions, read_database_features, sift_extraction_options

logger = logging.getLogger(__name__)

Matcher = Literal["auto", "exhaustive", "sequential", "retrieval", "sequential_retrieval"]
MapperName = Literal["incremental", "hierarchical"]


@dataclass(kw_only=True)
class SparseOptions:
    """Options of :func:`reconstruct_sparse`."""

    max_image_size: int = 1200  # SIFT runs on images downscaled to at most this size (the
    # dense stage's undistorted images are as large: 2D and 3D features see one resolution)
    max_num_features: int = 8192  # SIFT features per image
    # the pyramid's first octave: -1 (COLMAP's default, SfM's) starts from the image doubled;
    # a later one drops the finest octaves and keeps the same coarsest one (the query SIFT of
    # the Descriptor-Matcher, localize.sift_first_octave; docs/method.md, step 9)
    first_octave: int = -1
    # image pairs: auto is exhaustive up to exhaustive_max_images images, retrieval beyond;
    # sequential_retrieval is the union of the sequential and the retrieval pairs (video)
    matcher: Matcher = "auto"
    exhaustive_max_images: int = 50
    sequential_overlap: int = 20  # sequential(_retrieval): each image with this many next ones
    retrieval_neighbours: int = 20  # retrieval: each image with this many most similar ones
    # mapping: a global bundle adjustment each time the model has grown by this factor in
    # registered images or in points since the last one (COLMAP's ba_global_frames_ratio and
    # ba_global_points_ratio; its default 1.1); the model's final global adjustment is kept
    global_ba_ratio: float = 1.5
    # ... and each of its Levenberg-Marquardt runs stops once an iteration lowers the cost by
    # less than this share (Ceres' function_tolerance; COLMAP's 0 runs every one of its 50
    # iterations, five times over with its retriangulation)
    global_ba_tolerance: float = 0.0
    # ... and factorise the reduced camera system directly (sparse Cholesky) up to this many
    # registered images, iterative Schur beyond (COLMAP's 1,000, which its own loop does not
    # let one change; another value runs the loop of descloc.sfm.controller)
    direct_solver_max_images: int = COLMAP_DIRECT_SOLVER_MAX_IMAGES
    # mapping: image pairs with fewer verified matches than this are left out of the scene
    # graph (COLMAP's min_num_matches, default 15)
    min_num_matches: int = 15
    # mapping: COLMAP's incremental mapper over all photos, or its hierarchical one (the scene
    # graph cut into overlapping clusters of at most hierarchical_leaf_images photos, each
    # mapped incrementally, the clusters side by side one per thread, then merged)
    mapper: MapperName = "incremental"
    hierarchical_leaf_images: int = 500  # COLMAP's default leaf size ...
    hierarchical_overlap_images: int = 50  # ... and photos each cluster shares with the next
    num_threads: int = 2
    seed: int = 0
    deterministic: bool = False  # extract, match and map on one thread: the same model bit
    # for bit (on several, COLMAP numbers the images in the order their extraction finishes,
    # and its RANSAC and bundle adjustment are not repeatable)

    def __post_init__(self) -> None:
        if self.mapper != "incremental" and (
            self.direct_solver_max_images != COLMAP_DIRECT_SOLVER_MAX_IMAGES
        ):
            raise ValueError(
                f"sparse.direct_solver_max_images {self.direct_solver_max_images}: only the "
                f"incremental mapper takes it (sparse.mapper is {self.mapper!r})"
            )

    @property
    def sfm_threads(self) -> int:
        """Threads of COLMAP's extraction, matching and mapping."""
        return 1 if self.deterministic else self.num_threads

    @property
    def sift(self) -> SiftOptions:
        """The SIFT of the train images (and, with the same settings, of the queries)."""
        return SiftOptions(
            max_image_size=self.max_image_size,
            max_num_features=self.max_num_features,
            first_octave=self.first_octave,
            num_threads=self.sfm_threads,
        )


def _camera_groups(
    image_names: list[str], cameras: Mapping[str, Camera]
) -> list[tuple[Camera, list[str]]]:
    """Images grouped by identical intrinsics, in order of first appearance."""
    groups: dict[Camera, list[str]] = {}
    for name in image_names:
        if name not in cameras:
            raise KeyError(f"No camera given for image {name!r}")
        groups.setdefault(cameras[name], []).append(name)
    return list(groups.items())


def imported_pairs(
    descriptors: Mapping[str, Any],
    options: SparseOptions,
    *,
    matcher: Literal["retrieval", "sequential_retrieval"],
) -> list[tuple[str, str]]:
    """The image pairs COLMAP matches for ``matcher`` retrieval (each image with its
    ``retrieval_neighbours`` most similar) or sequential_retrieval (those and each image with
    its ``sequential_overlap`` next ones in name order), from each image's SIFT
    ``descriptors``."""
    pairs = retrieval_pairs(descriptors, neighbours=options.retrieval_neighbours, seed=options.seed)
    retrieved = len(pairs)
    if matcher == "sequential_retrieval":
        sequential = sequential_pairs(list(descriptors), overlap=options.sequential_overlap)
        pairs = sorted(set(pairs) | set(sequential))
    logger.info("sparse: %d image pairs (%d by retrieval; exhaustive: %d)", len(pairs),
                retrieved, len(descriptors) * (len(descriptors) - 1) // 2)  # fmt: skip
    return pairs


def incremental_mapping_options(
    options: SparseOptions, *, fixed_intrinsics: bool
) -> pycolmap.IncrementalPipelineOptions:
    """COLMAP's incremental mapper as the sparse stage runs it: seeded, ``options``' threads
    and global adjustments' ratio and tolerance; ``fixed_intrinsics`` holds the cameras'
    intrinsics."""
    mapping = pycolmap.IncrementalPipelineOptions()
    mapping.num_threads = options.sfm_threads
    mapping.random_seed = options.seed
    mapping.mapper.num_threads = options.sfm_threads
    mapping.mapper.random_seed = options.seed
    mapping.triangulation.random_seed = options.seed
    mapping.ba_global_frames_ratio = options.global_ba_ratio
    mapping.ba_global_points_ratio = options.global_ba_ratio
    mapping.ba_global_function_tolerance = options.global_ba_tolerance
    mapping.min_num_matches = options.min_num_matches
    if fixed_intrinsics:
        mapping.ba_refine_focal_length = False
        mapping.ba_refine_principal_point = False
        mapping.ba_refine_extra_params = False
        mapping.mapper.abs_pose_refine_focal_length = False
        mapping.mapper.abs_pose_refine_extra_params = False
    return mapping


def map_sparse(
    database: Path,
    image_dir: Path,
    output_dir: Path,
    options: SparseOptions,
    *,
    fixed_intrinsics: bool,
) -> dict[int, pycolmap.Reconstruction]:
    """COLMAP's mapping (``options.mapper``) of a matched ``database`` into
    ``output_dir``/<k>: the models."""
    incremental = incremental_mapping_options(options, fixed_intrinsics=fixed_intrinsics)
    colmap_solver = options.direct_solver_max_images == COLMAP_DIRECT_SOLVER_MAX_IMAGES
    if options.mapper == "incremental" and colmap_solver:
        return pycolmap.incremental_mapping(database, image_dir, output_dir, options=incremental)
    if options.mapper == "incremental":
        return incremental_mapping(
            database,
            image_dir,
            output_dir,
            incremental,
            direct_solver_max_images=options.direct_solver_max_images,
        )
    hierarchical = pycolmap.HierarchicalPipelineOptions()
    hierarchical.num_threads = hierarchical.num_workers = options.sfm_threads
    hierarchical.clustering_options.leaf_max_num_images = options.hierarchical_leaf_images
    hierarchical.clustering_options.image_overlap = options.hierarchical_overlap_images
    incremental.ba_refine_sensor_from_rig = False  # one camera per photo: no rig to refine
    hierarchical.incremental_options = incremental
    return pycolmap.hierarchical_mapping(database, image_dir, output_dir, options=hierarchical)


def extract_features(
    database: Path,
    image_dir: Path,
    image_names: list[str],
    cameras: dict[str, Camera] | None,
    options: SparseOptions,
) -> None:
    """COLMAP's SIFT of ``image_names`` into ``database``: without ``cameras`` COLMAP
    estimates a camera per image; with them, one fixed camera per group of images that share
    intrinsics."""
    extraction = sift_extraction_options(options.sift)
    groups: list[tuple[Camera | None, list[str]]] = [(None, image_names)]
    if cameras is not None:
        groups = list(_camera_groups(image_names, cameras))
    for camera, names in groups:
        extra: dict[str, Any] = {"camera_mode": pycolmap.CameraMode.AUTO}
        if camera is not None:
            reader = pycolmap.ImageReaderOptions()
            reader.camera_model = camera.model
            reader.camera_params = ",".join(f"{p:.17g}" for p in camera.params)
            extra = {"camera_mode": pycolmap.CameraMode.SINGLE, "reader_options": reader}
        pycolmap.extract_features(
            database,
            image_dir,
            image_names=names,
            extraction_options=extraction,
            device=pycolmap.Device.cpu,
            **extra,
        )


def match_features(
    database: Path, work_dir: Path, image_names: list[str], options: SparseOptions
) -> None:
    """COLMAP's matching and geometric verification of the pairs of ``options.matcher`` (auto:
    exhaustive up to ``exhaustive_max_images``, else retrieval); retrieval's pairs are
    written to ``work_dir``/pairs.txt."""
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = options.sfm_threads
    matcher = options.matcher
    if matcher == "auto":
        matcher = "exhaustive" if len(image_names) <= options.exhaustive_max_images else "retrieval"
    if matcher == "exhaustive":
        pycolmap.match_exhaustive(database, matching_options=matching, device=pycolmap.Device.cpu)
    elif matcher == "sequential":
        pairing = pycolmap.SequentialPairingOptions()
        pairing.num_threads = options.sfm_threads
        pairing.overlap = options.sequential_overlap
        pycolmap.match_sequential(
            database, matching_options=matching, pairing_options=pairing, device=pycolmap.Device.cpu
        )
    elif matcher in ("retrieval", "sequential_retrieval"):
        features = read_database_features(database, image_names)
        pairs = imported_pairs(
            {name: f.descriptors for name, f in features.items()}, options, matcher=matcher
        )
        pairing = pycolmap.ImportedPairingOptions()
        pairing.match_list_path = write_pairs(work_dir / "pairs.txt", pairs)
        pycolmap.match_image_pairs(
            database, matching_options=matching, pairing_options=pairing, device=pycolmap.Device.cpu
        )
    else:
        raise ValueError(f"Unknown matcher: {options.matcher!r}")


def reconstruct_sparse(
    image_dir: Path,
    work_dir: Path,
    *,
    image_names: list[str],
    cameras: dict[str, Camera] | None = None,
    refine_intrinsics: bool = False,
    options: SparseOptions,
) -> pycolmap.Reconstruction:
    """Run COLMAP SIFT extraction, matching and incremental mapping on ``image_names`` (relative
    to ``image_dir``); returns the model with the most registered images.

    With ``cameras``, images with equal intrinsics share one camera whose intrinsics are held
    fixed (or only start the refinement, with ``refine_intrinsics``); without, COLMAP guesses
    a SIMPLE_RADIAL camera per image size and refines it.
    ``work_dir`` receives ``database.db`` (rebuilt on every call) and ``sparse/<k>/`` models.
    """
    if not image_names:
        raise ValueError("reconstruct_sparse: no images given")
    image_dir, work_dir = Path(image_dir), Path(work_dir)
    for name in image_names:
        if not (image_dir / name).is_file():
            raise MissingInputError(f"No image at {image_dir / name}")
    work_dir.mkdir(parents=True, exist_ok=True)
    database = work_dir / "database.db"
    for stale in (database, work_dir / "database.db-wal", work_dir / "database.db-shm"):
        stale.unlink(missing_ok=True)
    pycolmap.set_random_seed(options.seed)
    t0 = time.perf_counter()

    extract_features(database, image_dir, image_names, cameras, options)
    t1 = time.perf_counter()
    match_features(database, work_dir, image_names, options)
    t2 = time.perf_counter()

    fixed = cameras is not None and not refine_intrinsics  # known intrinsics: held fixed
    sparse_dir = work_dir / "sparse"
    sparse_dir.mkdir(exist_ok=True)
    models = map_sparse(database, image_dir, sparse_dir, options, fixed_intrinsics=fixed)
    t3 = time.perf_counter()
    if not models:
        raise InputError(
            f"COLMAP reconstructed no model from the {len(image_names)} images in {image_dir} "
            "(too little texture or overlap?)"
        )
    best = max(models.values(), key=lambda r: r.num_reg_images())
    logger.info(
        "sparse: %d/%d images registered (%d models, %d points); extract %.1f s, match %.1f s, "
        "map %.1f s",
        best.num_reg_images(),
        len(image_names),
        len(models),
        best.num_points3D(),
        t1 - t0,
        t2 - t1,
        t3 - t2,
    )
    return best


@dataclass(kw_only=True)
class SparseStageOptions:
    """Options of rule sparse (the `sparse` and `align` config sections)."""

    sfm: SparseOptions
    known_intrinsics: Literal["fixed", "refine"] = "fixed"  # how cameras.csv is used, if present
    align: AlignOptions


def stage_options(params: Mapping[str, Any], *, seed: int, threads: int) -> SparseStageOptions:
    """SparseStageOptions from a dataset's validated ``params`` (sections sparse and align,
    and the switch deterministic)."""
    sp, al = params["sparse"], params["align"]
    return SparseStageOptions(
        sfm=SparseOptions(
            max_image_size=sp["max_image_size"],
            max_num_features=sp["max_num_features"],
            matcher=sp["matcher"],
            exhaustive_max_images=sp["exhaustive_max_images"],
            sequential_overlap=sp["sequential_overlap"],
            retrieval_neighbours=sp["retrieval_neighbours"],
            global_ba_ratio=sp["global_ba_ratio"],
            global_ba_tolerance=sp["global_ba_tolerance"],
            mapper=sp["mapper"],
            hierarchical_leaf_images=sp["hierarchical_leaf_images"],
            hierarchical_overlap_images=sp["hierarchical_overlap_images"],
            direct_solver_max_images=sp["direct_solver_max_images"],
            min_num_matches=sp["min_num_matches"],
            num_threads=threads,
            seed=seed,
            deterministic=bool(params["deterministic"]),
        ),
        known_intrinsics=sp["known_intrinsics"],
        align=AlignOptions(
            max_error=al["max_error"],
            max_error_rel=al["max_error_rel"],
            min_inliers=al["min_inliers"],
            seed=seed,
        ),
    )
