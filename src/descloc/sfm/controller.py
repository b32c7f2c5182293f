"""COLMAP's incremental mapping loop, driven from Python so that its global bundle adjustments
take a setting COLMAP's own loop does not expose.

COLMAP's ``IncrementalPipeline`` builds each global bundle adjustment's options itself, and
above ``max_num_images_direct_sparse_cpu_solver`` registered images (1,000) they switch Ceres
from a sparse Cholesky factorisation of the reduced camera system to iterative Schur (conjugate
gradients), which on the 1,077-photo street made each Levenberg-Marquardt iteration several
times slower (docs/performance.md, "Mapping"). A street's camera system is banded, so the
direct factorisation stays cheap well beyond 1,000 photos.

:func:`incremental_mapping` runs the same steps as ``pycolmap.incremental_mapping`` in the
same order, each one COLMAP's own (``IncrementalMapper``: initial pair, registration with the
structure-less fallback, triangulation, local and global refinement, filtering), and differs
only in that limit (``direct_solver_max_images``). With COLMAP's limit it returns the same
models, bit for bit on one thread (tests/sfm/test_controller.py).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import pycolmap

logger = logging.getLogger(__name__)

Status = pycolmap.IncrementalPipelineStatus
MIN_INITIAL_REGISTRATION_TRIALS = 30  # COLMAP's kMinNumInitialRegTrials
INITIALIZATION_RELAXATIONS = 2  # COLMAP's kNumInitRelaxations
COLMAP_DIRECT_SOLVER_MAX_IMAGES = (
    pycolmap.CeresBundleAdjustmentOptions().max_num_images_direct_sparse_cpu_solver
)


def global_adjustment_options(
    options: pycolmap.IncrementalPipelineOptions, direct_solver_max_images: int
) -> pycolmap.BundleAdjustmentOptions:
    """COLMAP's global bundle adjustment options for ``options``, with a direct solver up to
    ``direct_solver_max_images`` registered images (dense Schur up to COLMAP's 50 or one
    image fewer, sparse Schur above) and iterative Schur beyond."""
    if direct_solver_max_images < 2:
        raise ValueError(f"direct_solver_max_images {direct_solver_max_images}: at least 2")
    ba = options.get_global_bundle_adjustment()
    ceres = ba.ceres
    ceres.max_num_images_direct_sparse_cpu_solver = direct_solver_max_images
    ceres.max_num_images_direct_dense_cpu_solver = min(
        ceres.max_num_images_direct_dense_cpu_solver, direct_solver_max_images - 1
    )
    return ba


class _Run:
    """One mapping run: COLMAP's pipeline object (its database cache, models, options and
    the steps it exposes) and the loop of its ``Reconstruct`` and ``ReconstructSubModel``."""

    def __init__(
        self,
        pipeline: pycolmap.IncrementalPipeline,
        options: pycolmap.IncrementalPipelineOptions,
        direct_solver_max_images: int,
    ):
        self.pipeline = pipeline
        self.options = options
        self.cache = pipeline.database_cache
        self.models = pipeline.reconstruction_manager
        self.global_ba = global_adjustment_options(options, direct_solver_max_images)
        self.local_ba = options.get_local_bundle_adjustment()
        self.triangulation = options.get_triangulation()

    def global_refinement(self, mapper: pycolmap.IncrementalMapper, mapper_options) -> None:
        """Retriangulation and global bundle adjustment rounds, then frame filtering
        (COLMAP's IterativeGlobalRefinement, with this run's solver limit)."""
        o = self.options
        t0 = time.perf_counter()
        mapper.iterative_global_refinement(
            o.ba_global_max_refinements,
            o.ba_global_max_refinement_change,
            mapper_options,
            self.global_ba,
            self.triangulation,
        )
        mapper.filter_frames(mapper_options)
        logger.debug("global refinement at %d images: %.1f s",
                     mapper.reconstruction.num_reg_frames(), time.perf_counter() - t0)  # fmt: skip

    def register_next(self, mapper, mapper_options, reconstruction) -> int | None:
        """The first of the mapper's next images that registers, or None: a pass over the
        structure-based candidates (2D-3D), then, if none registered and the fallback is on,
        a pass over the structure-less ones (2D-2D), as COLMAP's loop."""
        o = self.options
        if o.structure_less_registration_only:
            passes = [True]
        else:
            passes = [False, True] if o.structure_less_registration_fallback else [False]
        for structure_less in passes:
            register = (
                mapper.register_next_structure_less_image
                if structure_less
                else mapper.register_next_image
            )
            for trial, image_id in enumerate(
                mapper.find_next_images(mapper_options, structure_less)
            ):
                if register(mapper_options, image_id):
                    logger.debug("registered image #%d (structure-less: %s)", image_id,
                                 structure_less)  # fmt: skip
                    return image_id
                if (
                    trial >= MIN_INITIAL_REGISTRATION_TRIALS
                    and reconstruction.num_reg_frames() < o.min_model_size
                ):
                    break  # a poor initial pair: give up on this model
        return None

    def sub_model(self, mapper, mapper_options, reconstruction) -> Status:
        """Grow one model from an initial pair until no further image registers (COLMAP's
        ReconstructSubModel)."""
        o = self.options
        mapper.begin_reconstruction(reconstruction)
        if reconstruction.num_reg_frames() == 0:
            status = self.pipeline.initialize_reconstruction(mapper, mapper_options, reconstruction)
            if status != Status.SUCCESS:
                return status
        self.pipeline.callback(pycolmap.IncrementalPipelineCallback.INITIAL_IMAGE_PAIR_REG_CALLBACK)
        ba_frames, ba_points = reconstruction.num_reg_frames(), reconstruction.num_points3D()
        registered = previous = True
        while registered or previous:
            if self.pipeline.check_reached_max_runtime():
                return Status.INTERRUPTED
            previous, registered = registered, False
            # no candidate left is no registration: one more global refinement, as COLMAP's
            image_id = self.register_next(mapper, mapper_options, reconstruction)
            if image_id is not None:
                registered = True
                for data_id in reconstruction.image(image_id).frame.data_ids:
                    if data_id.sensor_id.type == pycolmap.SensorType.CAMERA:
                        mapper.triangulate_image(self.triangulation, data_id.id)
                mapper.iterative_local_refinement(
                    o.ba_local_max_refinements,
                    o.ba_local_max_refinement_change,
                    mapper_options,
                    self.local_ba,
                    self.triangulation,
                    image_id,
                )
                if self.pipeline.check_run_global_refinement(reconstruction, ba_frames, ba_points):
                    self.global_refinement(mapper, mapper_options)
                    ba_frames = reconstruction.num_reg_frames()
                    ba_points = reconstruction.num_points3D()
                if o.extract_colors:
                    reconstruction.extract_colors_for_image(image_id, o.image_path)
                self.pipeline.callback(pycolmap.IncrementalPipelineCallback.NEXT_IMAGE_REG_CALLBACK)
            if mapper.num_shared_reg_images() >= o.max_model_overlap:
                break
            if not registered and previous:  # one final global refinement, then one more try
                self.global_refinement(mapper, mapper_options)
        if (
            reconstruction.num_reg_frames() > 0
            and reconstruction.num_reg_frames() != ba_frames
            and reconstruction.num_points3D() != ba_points
        ):
            self.global_refinement(mapper, mapper_options)
        return Status.SUCCESS

    def reconstruct(self, mapper, mapper_options, *, continue_reconstruction: bool) -> Status:
        """Models from up to init_num_trials initial pairs (COLMAP's Reconstruct): STOP when
        mapping is over (enough models, every image, or an interrupt), else CONTINUE."""
        o = self.options
        for trial in range(o.init_num_trials):
            if self.pipeline.check_reached_max_runtime():
                return Status.STOP
            index = self.models.add() if not continue_reconstruction or trial > 0 else 0
            reconstruction = self.models.get(index)
            status = self.sub_model(mapper, mapper_options, reconstruction)
            if status == Status.INTERRUPTED:  # kept as it is
                reconstruction.update_point_3d_errors()
                mapper.end_reconstruction(False)
                return Status.STOP
            if status in (Status.NO_INITIAL_PAIR, Status.BAD_INITIAL_PAIR,
                          Status.UNKNOWN_SENSOR_FROM_RIG):  # fmt: skip
                mapper.end_reconstruction(True)
                self.models.delete(index)
                if status == Status.BAD_INITIAL_PAIR:  # the next trial tries another pair
                    continue
                if status == Status.UNKNOWN_SENSOR_FROM_RIG:
                    return Status.STOP
                return Status.CONTINUE  # no pair left: only relaxed thresholds can find one
            if status != Status.SUCCESS:
                raise RuntimeError(f"COLMAP mapping: unexpected status {status}")
            total = mapper.num_total_reg_images()
            min_size = min(0.8 * self.cache.num_images(), o.min_model_size)
            if (
                o.multiple_models
                and self.models.size() > 1
                and reconstruction.num_reg_frames() < min_size
            ) or reconstruction.num_reg_frames() == 0:
                mapper.end_reconstruction(True)
                self.models.delete(index)
            else:
                reconstruction.update_point_3d_errors()
                mapper.end_reconstruction(False)
            self.pipeline.callback(pycolmap.IncrementalPipelineCallback.LAST_IMAGE_REG_CALLBACK)
            if (
                not o.multiple_models
                or self.models.size() >= o.max_num_models
                or total >= self.cache.num_images() - 1
            ):
                return Status.STOP
        return Status.CONTINUE

    def run(self) -> None:
        """COLMAP's Run: reconstruct, then twice relax the initial pair's thresholds while
        images are left."""
        mapper = pycolmap.IncrementalMapper(self.cache)
        mapper_options = self.options.get_mapper()
        n = self.cache.num_images()

        def over() -> bool:
            return mapper.num_total_reg_images() == n or self.pipeline.check_reached_max_runtime()

        def halve_inliers() -> None:
            mapper_options.init_min_num_inliers //= 2

        def halve_angle() -> None:
            mapper_options.init_min_tri_angle /= 2

        if self.reconstruct(mapper, mapper_options, continue_reconstruction=False) == Status.STOP:
            return
        for _ in range(INITIALIZATION_RELAXATIONS):
            for relax in (halve_inliers, halve_angle):
                if over():
                    return
                relax()
                mapper.reset_initialization_stats()
                if self.reconstruct(mapper, mapper_options, continue_reconstruction=False) == (
                    Status.STOP
                ):
                    return


def incremental_mapping(
    database: Path,
    image_dir: Path,
    output_dir: Path,
    options: pycolmap.IncrementalPipelineOptions,
    *,
    direct_solver_max_images: int = COLMAP_DIRECT_SOLVER_MAX_IMAGES,
) -> dict[int, pycolmap.Reconstruction]:
    """COLMAP's incremental mapping of the matched ``database`` into ``output_dir``/<k>, as
    ``pycolmap.incremental_mapping``, with global bundle adjustments that factorise the reduced
    camera system directly up to ``direct_solver_max_images`` registered images (COLMAP: 1,000)."""
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    options.image_path = str(image_dir)
    models = pycolmap.ReconstructionManager()
    pipeline = pycolmap.IncrementalPipeline(options, pycolmap.Database.open(database), models)
    _Run(pipeline, options, direct_solver_max_images).run()
    out: dict[int, pycolmap.Reconstruction] = {}
    for index in range(models.size()):
        (output_dir / str(index)).mkdir(exist_ok=True)
        models.get(index).write(output_dir / str(index))
        out[index] = models.get(index)
    return out
