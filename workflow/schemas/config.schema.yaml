$schema: "https://json-schema.org/draft/2020-12/schema"
title: descloc workflow configuration
description: >
  Datasets and stage parameters. Every stage parameter has its default here; a dataset's
  `overrides` replace them for that dataset only. Unknown keys are errors.
type: object
additionalProperties: false
properties:
  data_root:
    type: string
    default: ../shared/data
    description: Folder that local datasets' `source.path` is relative to (relative to the repository root).
  seed:
    type: integer
    minimum: 0
    default: 0
    description: Seed of every random choice (splits, scene, sampling, forests); same seed, same results.
  targets:
    type: array
    items: {type: string}
    default: [synthetic]
    description: Datasets the default target (`snakemake` with no target) builds.
  paper_datasets:
    type: array
    items: {enum: [southbuilding, notredame, shopfacade, oldhospital, heads, fire, pumpkin]}
    uniqueItems: true
    default: [southbuilding, notredame, shopfacade, oldhospital, heads, fire, pumpkin]
    description: "The paper's datasets that target all_tables builds (their tables 1-7, and table 8 with these; table 8's other datasets are rendered \"not run\"). Each table `results/paper/table{n}.csv` on its own needs only its dataset."
  params:
    $ref: "#/$defs/params"
    default: {}
    description: Stage parameters for every dataset.
  datasets:
    type: object
    description: Datasets by name (lower-case letters, digits, underscore).
    propertyNames: {pattern: "^[a-z][a-z0-9_]*$"}
    additionalProperties: {$ref: "#/$defs/dataset"}
    minProperties: 1
required: [datasets]

$defs:
  params:
    type: object
    additionalProperties: false
    properties:
      deterministic:
        type: boolean
        default: false
        description: >
          Make the whole chain repeatable bit for bit (the same config gives the same
          errors.csv and tables): COLMAP's feature extraction, matching, incremental mapping
          and stereo fusion run on one thread (on several, COLMAP numbers the images in the
          order their extraction finishes, and its RANSAC and bundle adjustment are not
          repeatable), and so does align_scan's registration (open3d's RANSAC is not
          repeatable on several); every other step is repeatable on any number of threads
          with the seed. Costs time in the sparse and dense stages.
      ingest:
        type: object
        default: {}
        additionalProperties: false
        properties:
          link_images:
            type: boolean
            default: true
            description: Put symbolic links (true) or copies (false) of the images in results/{dataset}/dataset/images/.
          min_fov_deg: {type: number, exclusiveMinimum: 0, maximum: 179, default: 10, description: "A camera (cameras.csv, EXIF of format photos; cli localize's --camera, EXIF, --default-focal-factor) whose field of view across the image's larger side is below this is refused naming the photo - outside [min_fov_deg, max_fov_deg] no real photo camera exists, and P3P on such a camera gives a far-off pose that still registers."}
          max_fov_deg: {type: number, exclusiveMinimum: 0, maximum: 179, default: 150, description: "... and above this (150 - the widest rectilinear lenses; a fisheye needs its own camera model)."}
      sparse:
        type: object
        default: {}
        additionalProperties: false
        description: COLMAP structure from motion over train and query images.
        properties:
          max_image_size: {type: integer, minimum: 64, default: 1200, description: "SIFT extraction (SfM, training pairs and queries) downscales images to at most this size (pixels); the dense stage's default is the same."}
          max_num_features: {type: integer, minimum: 100, default: 8192, description: SIFT features per image.}
          matcher:
            enum: [auto, exhaustive, sequential, retrieval, sequential_retrieval]
            default: auto
            description: Image pairs to match; auto is exhaustive up to exhaustive_max_images images, retrieval beyond; sequential pairs each image with the next sequential_overlap in name order (video); retrieval matches each image with its retrieval_neighbours most similar images (bag of visual words learnt from the dataset's own SIFT, tf-idf; descloc.sfm.retrieval); sequential_retrieval is the union of the two (video frames in name order, with retrieval closing loops, as hloc's and COLMAP's sequential matching with loop detection).
          retrieval_neighbours: {type: integer, minimum: 1, default: 20, description: "Matcher retrieval: each image is matched with this many most similar images (pairs are the union, so an image can have more)."}
          exhaustive_max_images: {type: integer, minimum: 2, default: 50, description: "Largest image count matched exhaustively by matcher auto (exhaustive matching is quadratic in the image count: 90 images are 4005 pairs)."}
          global_ba_ratio: {type: number, minimum: 1.0, default: 1.5, description: "Mapping: COLMAP runs a global bundle adjustment each time the model has grown by this factor in registered images or in 3D points since the last one (its ba_global_frames_ratio and ba_global_points_ratio); larger is faster (COLMAP's default 1.1; 1.5 measured 0.73x the sparse stage's time on synthetic, camera errors unchanged: docs/performance.md), and the final global adjustment of the model is always run."}
          global_ba_tolerance: {type: number, minimum: 0, maximum: 0.01, default: 0.0, description: "Mapping: each Levenberg-Marquardt run of a global bundle adjustment stops once an iteration lowers the cost by less than this share (Ceres' function_tolerance, its own default 1e-6). COLMAP's 0 runs all 50 iterations of each of up to 5 refinement rounds; from a few hundred photos these adjustments are most of the mapping: on the 1,077-photo street 1e-6 had 1,057 photos registered after 20 min, where 0 had 667 after 36.5 min, but a later run at 1e-6 gave a folded model (train centres 4.6 m off; docs/performance.md)."}
          direct_solver_max_images: {type: integer, minimum: 2, default: 1000, description: "Mapping: global bundle adjustments solve the reduced camera system by sparse Cholesky factorisation up to this many registered images and by iterative Schur (conjugate gradients) beyond. 1000 is COLMAP's fixed limit and runs COLMAP's own mapping loop; another value runs the same steps from descloc.sfm.controller (sparse.mapper incremental only). A street's camera system is banded, so the direct solver stays cheap beyond 1,000 photos; on the 1,077-photo street iterative Schur took 30 s per iteration (docs/performance.md)."}
          min_num_matches: {type: integer, minimum: 1, default: 15, description: "Mapping: image pairs with fewer geometrically verified matches than this are left out of the scene graph (COLMAP's min_num_matches, its default 15). On a long street of similar facades retrieval pairs photos hundreds of metres apart, and random matches pass the fundamental matrix's verification with 15-26 inliers; those pairs join distant tracks and fold the model (docs/performance.md)."}
          sequential_overlap: {type: integer, minimum: 1, default: 20, description: Matchers sequential and sequential_retrieval pair each image with this many following ones in name order.}
          mapper:
            enum: [incremental, hierarchical]
            default: incremental
            description: "Mapping: incremental is COLMAP's incremental mapper over all photos; hierarchical is COLMAP's hierarchical mapper (the scene graph cut into overlapping clusters of at most hierarchical_leaf_images photos, each mapped incrementally with the same settings, the clusters side by side one per thread, then merged by their shared photos); on the 1,077-photo street its clusters split and it was slower than incremental (docs/performance.md)."
          hierarchical_leaf_images: {type: integer, minimum: 10, default: 500, description: "Mapper hierarchical: the largest cluster, in photos, before its overlap with its neighbours (hierarchical_overlap_images) (COLMAP's default 500)."}
          hierarchical_overlap_images: {type: integer, minimum: 1, default: 50, description: "Mapper hierarchical: photos each cluster takes from its neighbours, so that the merge has shared photos to align them by (COLMAP's default 50)."}
          known_intrinsics:
            enum: [fixed, refine]
            default: fixed
            description: Where cameras.csv gives intrinsics, hold them fixed or only start bundle adjustment from them.
      align:
        type: object
        default: {}
        additionalProperties: false
        description: >
          Similarity transform of the reconstruction into the dataset's frame: from the train
          camera centres to their ground truth (method ground_truth), or by registering the
          MVS cloud to the dataset's scan (method scan, rule align_scan; ground truth, where
          there is any, is then used only for evaluation).
        properties:
          method:
            enum: [ground_truth, scan]
            default: ground_truth
            description: ground_truth fits the train camera centres to their ground-truth centres (where the dataset has none, COLMAP's frame and units are kept); scan registers the fused MVS cloud to scanner.ply (open3d FPFH + RANSAC with a scale search, then ICP with scale and point to plane).
          scan_voxel_rel: {type: number, exclusiveMinimum: 0, default: 0.02, description: "Method scan: voxel of the global search (FPFH radius 5 voxels), as a share of the scan's robust extent (RMS distance to its median point, central 90 %)."}
          scan_scale_range: {type: number, minimum: 1, default: 2.0, description: "Method scan: scales searched from the extent ratio's estimate / range to * range."}
          scan_scale_steps: {type: integer, minimum: 1, default: 9, description: "Method scan: scales tried in that range, log-spaced."}
          scan_ransac_iterations: {type: integer, minimum: 1000, default: 100000, description: "Method scan: RANSAC iterations per scale."}
          scan_min_fitness: {type: number, minimum: 0, maximum: 1, default: 0.2, description: "Method scan: refuse the alignment when less of the MVS cloud than this lies on the scan (within half a search voxel, before and after the final ICP). A scan that covers only part of the photos' view lowers it."}
          scan_min_overlap: {type: number, minimum: 0, maximum: 1, default: 0.05, description: "Method scan: refuse when less of the scan than this is covered by the aligned MVS cloud (within the final threshold)."}
          scan_max_ambiguity: {type: number, minimum: 0, maximum: 1, default: 0.9, description: "Method scan: refuse when a different placement scores at least this share of the best one's score."}
          scan_final_voxel_rel: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.125, description: "Method scan: voxel of the final ICP as a share of the search voxel; its inlier threshold is 2 such voxels."}
          scan_max_rmse_voxels: {type: number, exclusiveMinimum: 0, default: 1.5, description: "Method scan: refuse when the final inlier RMSE exceeds this many final voxels."}
          scan_max_points: {type: integer, minimum: 1000, default: 200000, description: "Method scan: each cloud is randomly thinned (seeded) to at most this many points first."}
          scan_initial:
            type: [object, "null"]
            default: null
            description: >
              Method scan, when the automatic search fails: a start for the ICP instead of the
              search, either {scale, rotation_wxyz, translation} of scan_from_model, or
              {model_points, scan_points}: three or more corresponding [x, y, z] points, in the
              sparse model's frame and in the scan's. Checked when the configuration is loaded
              (unknown keys, a form not whole, wrong lengths).
            additionalProperties: false
            properties:
              scale: {type: number, exclusiveMinimum: 0}
              rotation_wxyz: {type: array, items: {type: number}, minItems: 4, maxItems: 4}
              translation: {type: array, items: {type: number}, minItems: 3, maxItems: 3}
              model_points:
                type: array
                minItems: 3
                items: {type: array, items: {type: number}, minItems: 3, maxItems: 3}
              scan_points:
                type: array
                minItems: 3
                items: {type: array, items: {type: number}, minItems: 3, maxItems: 3}
            if: {type: object}
            then:
              oneOf:
                - required: [scale, rotation_wxyz, translation]
                  not: {anyOf: [{required: [model_points]}, {required: [scan_points]}]}
                - required: [model_points, scan_points]
                  not: {anyOf: [{required: [scale]}, {required: [rotation_wxyz]}, {required: [translation]}]}
          max_error: {type: [number, "null"], exclusiveMinimum: 0, default: null, description: RANSAC inlier distance in ground-truth units; null uses max_error_rel.}
          max_error_rel: {type: number, exclusiveMinimum: 0, default: 0.02, description: Inlier distance as a share of the train centres' bounding-box diagonal.}
          min_inliers: {type: integer, minimum: 3, default: 3, description: Fewer inlier centres fail the alignment.}
      dense:
        type: object
        default: {}
        additionalProperties: false
        description: The dense map (MVS + fusion, or a scanner's cloud) and its filtering.
        properties:
          map_source:
            enum: [mvs, scanner]
            default: mvs
            description: mvs builds the map by multi-view stereo; scanner uses the dataset's scanner.ply (in the ground-truth frame) instead.
          backend:
            enum: [auto, cuda, cpu]
            default: auto
            description: Stereo backend; auto runs COLMAP's CUDA PatchMatch where pycolmap has CUDA, else the CPU backend.
          mode:
            enum: [paper, strict]
            default: paper
            description: paper runs MVS on all images and drops points made only by query images; strict runs MVS on train images only.
          max_image_size: {type: integer, minimum: 64, default: 1200, description: Undistorted images for MVS are at most this size (pixels).}
          fusion:
            type: object
            default: {}
            additionalProperties: false
            description: COLMAP stereo fusion.
            properties:
              min_num_pixels: {type: integer, minimum: 1, default: 5, description: Consistent pixels needed for a fused point.}
              max_reproj_error: {type: number, exclusiveMinimum: 0, default: 2.0, description: Pixels.}
              max_depth_error: {type: number, exclusiveMinimum: 0, default: 0.01, description: Relative depth difference.}
              max_normal_error: {type: number, exclusiveMinimum: 0, default: 10.0, description: Degrees.}
          stereo:
            type: object
            default: {}
            additionalProperties: false
            description: The CPU stereo backend (descloc.mvs.CpuStereoOptions).
            properties:
              num_source_images: {type: integer, minimum: 1, default: 6, description: Source views per reference image, from sparse co-visibility.}
              num_depths: {type: integer, minimum: 8, default: 128, description: Most plane hypotheses per sweep direction.}
              window_radius: {type: integer, minimum: 1, default: 5, description: NCC window radius at full resolution.}
              top_k: {type: integer, minimum: 1, default: 3, description: Photo-consistency is the mean NCC of the best top_k source views.}
              ncc_threshold: {type: number, default: 0.45, description: Photometric acceptance of the aggregated NCC.}
              geom_consistency_views: {type: integer, minimum: 1, default: 2, description: A depth survives if consistent with this many neighbours.}
              geom_max_reproj_px: {type: number, exclusiveMinimum: 0, default: 1.0, description: Forward-backward reprojection bound (pixels).}
              geom_max_rel_depth_diff: {type: number, exclusiveMinimum: 0, default: 0.01, description: Relative depth difference bound.}
          sor_neighbors: {type: integer, minimum: 1, default: 20, description: Statistical outlier removal; k neighbours of the mean distance.}
          sor_std_ratio: {type: number, exclusiveMinimum: 0, default: 2.0, description: Statistical outlier removal drops points beyond mean + std_ratio * std.}
      features3d:
        type: object
        default: {}
        additionalProperties: false
        description: >
          3D keypoints and descriptors on the map (descloc.features3d.features.Features3DOptions). Lengths
          are multiples of a unit u, by default the map's median point spacing h (units; docs/method.md,
          step 5).
        properties:
          detector: {enum: [sift3d, harris3d], default: sift3d, description: The detector whose keypoints the training pairs and the matcher use.}
          descriptor: {enum: [rift], default: rift, description: The 3D descriptor.}
          units: {enum: [spacing, footprint, absolute], default: spacing, description: "spacing -> lengths below are multiples of h, the map's median point spacing; footprint -> multiples of footprint_factor x the SIFT pixel footprint (the median depth / focal length of the train photos' observations of sparse points, SIFT at sparse.max_image_size), so they follow what the photos see whatever the map's density (measured against spacing in docs/method.md, step 5); absolute -> map units."}
          footprint_factor: {type: number, exclusiveMinimum: 0, default: 1.4, description: "units footprint: u is this many SIFT pixel footprints, about the spacing h of a map made at the SIFT images' resolution (measured in docs/method.md, step 5)."}
          spacing: {type: [number, "null"], exclusiveMinimum: 0, default: null, description: h itself; null measures the map's median nearest-neighbour spacing.}
          sift_min_scale: {type: number, exclusiveMinimum: 0, default: 2.0, description: 3D SIFT smallest scale s0.}
          sift_octaves: {type: integer, minimum: 1, default: 4, description: 3D SIFT octaves.}
          sift_scales_per_octave: {type: integer, minimum: 1, default: 4, description: 3D SIFT scales per octave.}
          sift_min_contrast: {type: number, minimum: 0, default: 0.003, description: 3D SIFT DoG contrast threshold on 0..1 intensity.}
          harris_radius: {type: number, exclusiveMinimum: 0, default: 4.0, description: Harris 3D neighbourhood radius (normals and their covariance).}
          harris_threshold: {type: number, default: 1.0e-4, description: Harris 3D response threshold.}
          gradient_radius: {type: number, exclusiveMinimum: 0, default: 3.0, description: Intensity-gradient (and normal) neighbourhood radius.}
          rift_radius: {type: number, exclusiveMinimum: 0, default: 8.0, description: RIFT support radius.}
          rift_distance_bins: {type: integer, minimum: 1, default: 4, description: RIFT distance bins.}
          rift_gradient_bins: {type: integer, minimum: 1, default: 8, description: RIFT gradient-orientation bins.}
      train_pairs:
        type: object
        default: {}
        additionalProperties: false
        description: ζ-matching training pairs, rule train_pairs (descloc.matching.train_pairs.PairsOptions; the section was called pairs before, a name still accepted with a warning); lengths in the 3D features' unit unless units says otherwise.
        properties:
          units: {enum: [features, spacing, absolute], default: features, description: "features -> alpha and beta are multiples of the 3D features' unit u (features3d.units); spacing -> multiples of h, the map's median point spacing; absolute -> map units."}
          alpha: {type: number, exclusiveMinimum: 0, default: 3.0, description: A 3D keypoint pairs with every sparse point closer than alpha (paper eq. 4).}
          beta: {type: number, exclusiveMinimum: 0, default: 50.0, description: Negative pairs are farther apart than beta.}
          negative_ratio: {type: number, minimum: 0, default: 8.0, description: Negatives per positive.}
          min_train_observations: {type: integer, minimum: 1, default: 2, description: Sparse points need this many train observations.}
          triangulation_max_error_px: {type: number, exclusiveMinimum: 0, default: 2.0, description: "A keypoint's position is triangulated from its positives (the train photos' observations of the sparse points it paired with; descloc.matching.positions); an observation within this reprojection error (pixels) is an inlier."}
          triangulation_min_angle_deg: {type: number, minimum: 0, default: 2.0, description: The triangulated position is kept only where its inliers' rays span at least this angle (else the cloud's point).}
          triangulation_min_photos: {type: integer, minimum: 2, default: 2, description: The triangulated position is kept only where its inliers lie in at least this many train photos.}
      matcher:
        type: object
        default: {}
        additionalProperties: false
        description: The Descriptor-Matcher (descloc.matching.matcher.MatcherOptions) and its candidate shortlist.
        properties:
          validation_fraction: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.15, description: Held-out share of the 3D keypoints (validation grouped by 3D keypoint).}
          search_keypoints:
            enum: [trained, all]
            default: trained
            description: The 3D keypoints a query's SIFT is matched against. trained, those with at least one positive training pair (what the forest learnt from the photos; a scanner's map has many the photos never show, which only distract); all, every keypoint of the map.
          grid:
            type: object
            default: {n_estimators: [32], max_depth: [12, 24], min_samples_leaf: [4], max_features: [sqrt]}
            description: Random Forest settings searched on the validation split (lists of values per sklearn parameter).
            additionalProperties: false
            properties:
              n_estimators: {type: array, minItems: 1, items: {type: integer, minimum: 1}}
              max_depth: {type: array, minItems: 1, items: {type: [integer, "null"], minimum: 1}}
              min_samples_leaf: {type: array, minItems: 1, items: {type: integer, minimum: 1}}
              min_samples_split: {type: array, minItems: 1, items: {type: integer, minimum: 2}}
              max_features: {type: array, minItems: 1, items: {type: [string, number]}}
          hard_negative_ratio: {type: integer, minimum: 0, default: 4, description: Hard negatives per positive, drawn from the positive's shortlist candidates farther than beta.}
          top1_queries: {type: integer, minimum: 10, default: 2000, description: Validation positives of the selection criterion (the forest ranks the true partner first among the shortlist).}
          max_tuning_pairs: {type: integer, minimum: 100, default: 60000, description: Pairs each grid setting is fitted on.}
          max_training_pairs: {type: integer, minimum: 100, default: 150000, description: Pairs of the final refit (a stratified random subset).}
          shortlist:
            enum: [cca, observations, exhaustive]
            default: observations
            description: >
              Candidate 3D keypoints per 2D feature. observations - the keypoints of the
              nearest 2D descriptors of the training photos that saw them (the positives of the
              training pairs, a faiss HNSW index; the forest is trained as with cca and decides
              among these candidates); cca (the paper's recipe) - the nearest in a space shared
              by the 2D and the 3D descriptors, whose recall falls as the map grows;
              exhaustive lets the forest score every pair (small maps only). docs/method.md,
              step 8.
          observation_length: {type: integer, minimum: 1, default: 32, description: "Shortlist observations - candidates per 2D feature (localize's pair budget does not lengthen it)."}
          shortlist_components: {type: integer, minimum: 1, default: 16, description: Dimensions of the CCA space.}
          shortlist_fit_pairs: {type: integer, minimum: 100, default: 20000, description: Positive pairs the CCA is fitted on.}
          shortlist_length:
            oneOf: [{type: integer, minimum: 1}, {const: auto}]
            default: auto
            description: Candidates per 2D feature; auto picks it from the validation recall curve.
          shortlist_max_length: {type: integer, minimum: 1, default: 200, description: The most candidates auto chooses.}
      localize:
        type: object
        default: {}
        additionalProperties: false
        description: Query localization (descloc.localization.localizers.LocalizeOptions, descloc.localization.robust.PoseOptions, descloc.localization.sfm_baseline.BaselineOptions).
        properties:
          chunks: {type: integer, minimum: 1, default: 2, description: "Independent jobs the query list is split into (with more chunks than queries, the extra ones are empty and valid)."}
          max_query_features: {type: [integer, "null"], minimum: 1, default: 3000, description: "Descriptor-Matcher uses at most this many (largest-scale) query features (null - all)."}
          sift_first_octave: {type: integer, minimum: -1, maximum: 2, default: -1, description: "The Descriptor-Matcher's query SIFT starts at this octave of the sparse stage's pyramid, whose coarsest octave it keeps (-1 - the sparse stage's extraction, from the image doubled; 0 - without the doubled image - about 3x faster SIFT and only features of scale 1.6 px and up, the ones max_query_features prefers; docs/method.md, step 9). The SfM baseline always uses the sparse stage's."}
          shortlist_length: {type: [integer, "null"], minimum: 1, default: null, description: Candidates per query feature; null derives it from pair_budget.}
          pair_budget: {type: [integer, "null"], minimum: 1, default: 500000, description: Pairs the forest scores per query, spread evenly over the query's features (null and no shortlist_length - the matcher's validated length).}
          min_shortlist_share:
            type: [number, "null"]
            exclusiveMinimum: 0
            maximum: 1
            default: null
            description: >
              Each query feature's candidates are at least this share of the searched 3D
              keypoints (null - none): the shortlist's recall at a fixed length falls as the
              map grows, so with a share the pairs scored per query grow with the map instead
              (docs/performance.md, "The paper's datasets at their size").
          min_score: {type: number, minimum: 0, maximum: 1, default: 0.0, description: A selected match needs at least this forest probability.}
          max_matches: {type: integer, minimum: 4, default: 1000, description: Best-scored one-to-one matches given to P3P + MLESAC.}
          max_per_keypoint: {type: integer, minimum: 1, default: 1, description: Query features one 3D keypoint may be matched with.}
          covisible_photos: {type: [integer, "null"], minimum: 1, default: 20, description: "Covisibility filter: each match votes for the train photos that saw its 3D keypoint (its vote split evenly among them), and only the matches whose keypoints one of this many most-voted photos saw go to P3P + MLESAC (null - every match, the paper's recipe). The right matches of a query are seen together by the few train photos near it, wrong ones spread over the map (docs/method.md, step 9)."}
          prefilter_trees: {type: [integer, "null"], minimum: 1, default: 4, description: "A cascade for the forest's cost per query: every shortlist candidate is scored by the forest's first prefilter_trees trees, and only each query feature's prefilter_keep best by that partial score by the whole forest (null - every candidate by the whole forest)."}
          prefilter_keep: {type: integer, minimum: 1, default: 16, description: Candidates per query feature the cascade scores with the whole forest.}
          keypoint_positions:
            enum: [observations, triangulated, cloud]
            default: observations
            description: >
              The 3D point each match gives P3P + MLESAC (docs/method.md, step 9). observations -
              the sparse point (SfM-triangulated) of the matched 3D keypoint's training
              observation whose SIFT is nearest to the query feature's (needs matcher.shortlist
              observations); triangulated - the keypoint's position triangulated from all its
              training observations (train_pairs.triangulation_*); cloud - the dense cloud's
              point, the paper's recipe. The forest's match is the same in all three.
          inlier_threshold_rel: {type: number, exclusiveMinimum: 0, default: 0.006, description: Inlier reprojection threshold as a share of the image's larger side.}
          inlier_threshold_min_px: {type: number, exclusiveMinimum: 0, default: 4.0, description: The threshold is at least this many pixels.}
          pose:
            type: object
            default: {}
            additionalProperties: false
            description: P3P inside MLESAC and the verification of a pose.
            properties:
              confidence: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.9999, description: Wanted chance of one all-inlier sample.}
              min_iterations: {type: integer, minimum: 0, default: 100, description: Samples drawn at least.}
              max_iterations: {type: integer, minimum: 1, default: 100000, description: Samples drawn at most.}
              min_inliers: {type: integer, minimum: 3, default: 12, description: A registered pose has at least this many inliers.}
              min_inlier_ratio: {type: number, minimum: 0, maximum: 1, default: 0.03, description: ... and at least this share of the matches as inliers.}
              min_coverage: {type: number, minimum: 0, maximum: 1, default: 0.02, description: ... and inliers whose convex hull covers this share of the image.}
              final_loss_scale_px: {type: [number, "null"], exclusiveMinimum: 0, default: 0.5, description: "The final pose refined by COLMAP's absolute-pose refinement of its inliers, a Cauchy loss of this scale in pixels, so that matches just within the threshold (to a neighbouring point) pull less than the precise ones (docs/method.md, step 9; null - the least squares of the local optimisation stand, the paper's recipe)."}
          baseline:
            type: object
            default: {}
            additionalProperties: false
            description: The SfM baseline (query SIFT against the sparse model's train descriptors).
            properties:
              ratio: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.8, description: Lowe's ratio test.}
              max_error_px: {type: number, exclusiveMinimum: 0, default: 12.0, description: RANSAC inlier threshold (pixels).}
              min_inliers: {type: integer, minimum: 3, default: 12, description: Registered with at least this many inliers.}
              ef_construction: {type: integer, minimum: 1, default: 80, description: "The index's HNSW build beam width (rule baseline_index; faiss's own default is 40): the build, on one thread so that it is reproducible, takes about proportionally longer, and the search finds the true nearest descriptors a little more often."}
      refine:
        type: object
        default: {}
        additionalProperties: false
        description: "The third method, descriptor_matcher_refined: each Descriptor-Matcher pose refined against the coloured dense map by rendering it and matching SIFT (descloc.localization.render_match.RenderMatchOptions), and verified (a pose whose render the photo does not match is reported unregistered). Sizes in pixels are of the working image."
        properties:
          enabled: {type: boolean, default: true, description: "false: no refinement; the tables, plots and figure show the two other methods only."}
          max_rounds: {type: integer, minimum: 1, default: 1, description: "Render-match-estimate rounds at most (fewer when the camera stops moving). With points sfm one round verifies and guides (a second gave the same medians on synthetic, herzjesu25 and templering; docs/method.md, section 3b); with points render, 2 pooled rounds are the earlier measured setting."}
          max_image_size: {type: integer, minimum: 64, default: 1200, description: Query and render are matched at most this size (pixels).}
          extractor: {enum: [opencv, colmap], default: opencv, description: "SIFT of both the query and the render: OpenCV's, or COLMAP's CPU SIFT (the Descriptor-Matcher's; slower)."}
          max_features: {type: integer, minimum: 1, default: 8192, description: SIFT keypoints per image at most.}
          contrast_threshold: {type: number, exclusiveMinimum: 0, default: 0.01, description: "OpenCV SIFT's contrastThreshold (OpenCV's default 0.04 finds a third of the keypoints on renders and measured worse)."}
          splat_scale: {type: number, exclusiveMinimum: 0, default: 3.0, description: "Splat diameter as a multiple of the map's spacing, projected at the point's depth."}
          max_splat_radius: {type: number, minimum: 0.5, default: 8.0, description: Largest splat radius (pixels).}
          fill_px: {type: number, minimum: 0, default: 3.0, description: Holes between splats are filled up to this many pixels from one (normalised convolution).}
          ratio: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.8, description: Lowe's ratio test between query and render keypoints.}
          search_radius_rel: {type: number, exclusiveMinimum: 0, default: 0.02, description: "Guided matching, first round: a render keypoint within this share of the larger side of the query keypoint's position."}
          later_radius_thresholds: {type: number, exclusiveMinimum: 0, default: 3.0, description: "... later rounds: within this many inlier thresholds (the pose is near by then)."}
          depth_tolerance: {type: number, exclusiveMinimum: 0, default: 0.01, description: "A render keypoint is lifted to 3D only where the render's depths around it agree within this share (no lifting across depth edges)."}
          edge_margin_px: {type: integer, minimum: 0, default: 0, description: "... over its 2x2 pixels grown by this many pixels on every side."}
          inlier_threshold_rel: {type: number, exclusiveMinimum: 0, default: 0.004, description: Inlier reprojection threshold as a share of the working image's larger side.}
          inlier_threshold_min_px: {type: number, exclusiveMinimum: 0, default: 2.0, description: The threshold is at least this many pixels.}
          min_inliers: {type: integer, minimum: 3, default: 50, description: "Verification: a first round with fewer inliers rejects the Descriptor-Matcher's pose."}
          min_inlier_ratio: {type: number, minimum: 0, maximum: 1, default: 0.3, description: "... as does one with a smaller share of its render matches as inliers."}
          converged_spacing: {type: number, exclusiveMinimum: 0, default: 0.05, description: "Rounds stop when the camera moves less than this many map spacings."}
          pool_rounds: {type: boolean, default: true, description: "The final pose is fitted to the inliers of every round together (each render gives independent correspondences); false keeps the last round's pose."}
          points:
            enum: [render, sfm]
            default: sfm
            description: "The 3D points of the final fit. sfm - the SfM model's points, matched to the photo's COLMAP SIFT as the Descriptor-Matcher extracted it (its localize chunk's features.npz) guided by the render's pose, each against the train observations' descriptors of the points projecting near it (descloc.localization.guided; its index is the SfM baseline's); the render rounds then verify and guide. render - the render's depth only, the dense map's accuracy (docs/method.md, section 3b)."
          sfm_radius_thresholds: {type: number, minimum: 1, default: 1.0, description: "points sfm - the first guided round's radius, in inlier thresholds of the full photo (inlier_threshold_rel of its larger side, at least inlier_threshold_min_px: where the render's inliers lie; 2 gave the same medians on synthetic, herzjesu25 and templering, 1.2x slower on herzjesu25)."}
          sfm_rounds: {type: integer, minimum: 1, default: 2, description: "points sfm - guided rounds; the later ones within one threshold of the pose before."}
          final_loss_scale_px: {type: [number, "null"], exclusiveMinimum: 0, default: 0.5, description: "points sfm - the final pose refined by COLMAP's absolute-pose refinement with a Cauchy loss of this scale (pixels), as localize.pose.final_loss_scale_px (null - none)."}
      resources:
        type: object
        default: {}
        additionalProperties: false
        description: >
          What each heavy rule's jobs ask of the scheduler: threads, memory (mem_mb) and run
          time (runtime, minutes), for Snakemake's own scheduler on one machine and for a
          cluster's (profiles/slurm). Memory and run time are a base plus a share per image
          (train + query) of the dataset: the ingested count (results/{dataset}/dataset/
          dataset.json) once ingestion has run, before that the synthetic scene's n_train +
          n_query or the dataset's declared `images`. Never changes a result; a dataset's
          overrides can size its own jobs. The rules not named here are light (tables,
          figures, downloads) and get the profile's default-resources.
        properties:
          threads:
            type: [integer, "null"]
            minimum: 1
            default: null
            description: >
              Threads of every heavy rule whose own `threads` is null. null: the run's --cores
              (Snakemake never gives a job more than --cores; a dry run without --cores plans
              with 1). Under a cluster executor --cores is the most threads one job gets
              (profiles/slurm sets it).
          synthesize_scene:
            type: object
            default: {}
            additionalProperties: false
            description: Rule synthesize_scene (renders the synthetic scene (images, depth, scan)).
            properties:
              threads: {type: [integer, "null"], minimum: 1, default: null, description: "Threads (null: resources.threads, else --cores)."}
              mem_mb: {type: integer, minimum: 100, default: 4000, description: Memory in MB, base.}
              mem_mb_per_image: {type: number, minimum: 0, default: 0.0, description: Memory in MB added per image.}
              runtime: {type: integer, minimum: 1, default: 30, description: Run time limit in minutes, base.}
              runtime_per_image: {type: number, minimum: 0, default: 0.1, description: Minutes added per image.}
          ingest:
            type: object
            default: {}
            additionalProperties: false
            description: One thread (the step has no parallel part). Rule ingest (reads the dataset into results/{dataset}/dataset/).
            properties:
              mem_mb: {type: integer, minimum: 100, default: 4000, description: Memory in MB, base.}
              mem_mb_per_image: {type: number, minimum: 0, default: 2.0, description: Memory in MB added per image.}
              runtime: {type: integer, minimum: 1, default: 30, description: Run time limit in minutes, base.}
              runtime_per_image: {type: number, minimum: 0, default: 0.02, description: Minutes added per image.}
          sparse:
            type: object
            default: {}
            additionalProperties: false
            description: Rule sparse (COLMAP SIFT, matching and incremental mapping).
            properties:
              threads: {type: [integer, "null"], minimum: 1, default: null, description: "Threads (null: resources.threads, else --cores)."}
              mem_mb: {type: integer, minimum: 100, default: 8000, description: Memory in MB, base.}
              mem_mb_per_image: {type: number, minimum: 0, default: 16.0, description: Memory in MB added per image.}
              runtime: {type: integer, minimum: 1, default: 60, description: Run time limit in minutes, base.}
              runtime_per_image: {type: number, minimum: 0, default: 1.0, description: Minutes added per image.}
          dense_mvs:
            type: object
            default: {}
            additionalProperties: false
            description: Rule dense_mvs (undistortion, stereo (CUDA PatchMatch or the CPU backend) and fusion).
            properties:
              threads: {type: [integer, "null"], minimum: 1, default: null, description: "Threads (null: resources.threads, else --cores)."}
              mem_mb: {type: integer, minimum: 100, default: 12000, description: Memory in MB, base.}
              mem_mb_per_image: {type: number, minimum: 0, default: 32.0, description: Memory in MB added per image.}
              runtime: {type: integer, minimum: 1, default: 60, description: Run time limit in minutes, base.}
              runtime_per_image: {type: number, minimum: 0, default: 3.0, description: Minutes added per image.}
          dense_map:
            type: object
            default: {}
            additionalProperties: false
            description: One thread (the step has no parallel part). Rule dense_map (outlier removal and the map).
            properties:
              mem_mb: {type: integer, minimum: 100, default: 8000, description: Memory in MB, base.}
              mem_mb_per_image: {type: number, minimum: 0, default: 16.0, description: Memory in MB added per image.}
              runtime: {type: integer, minimum: 1, default: 30, description: Run time limit in minutes, base.}
              runtime_per_image: {type: number, minimum: 0, default: 0.1, description: Minutes added per image.}
          align_scan:
            type: object
            default: {}
            additionalProperties: false
            description: Rule align_scan (registration of the MVS cloud to the scan (align.method scan)).
            properties:
              threads: {type: [integer, "null"], minimum: 1, default: null, description: "Threads (null: resources.threads, else --cores)."}
              mem_mb: {type: integer, minimum: 100, default: 8000, description: Memory in MB, base.}
              mem_mb_per_image: {type: number, minimum: 0, default: 0.0, description: Memory in MB added per image.}
              runtime: {type: integer, minimum: 1, default: 60, description: Run time limit in minutes, base.}
              runtime_per_image: {type: number, minimum: 0, default: 0.0, description: Minutes added per image.}
          features3d:
            type: object
            default: {}
            additionalProperties: false
            description: Rule features3d (3D keypoints and RIFT descriptors on the map).
            properties:
              threads: {type: [integer, "null"], minimum: 1, default: null, description: "Threads (null: resources.threads, else --cores)."}
              mem_mb: {type: integer, minimum: 100, default: 8000, description: Memory in MB, base.}
              mem_mb_per_image: {type: number, minimum: 0, default: 0.0, description: Memory in MB added per image.}
              runtime: {type: integer, minimum: 1, default: 60, description: Run time limit in minutes, base.}
              runtime_per_image: {type: number, minimum: 0, default: 0.0, description: Minutes added per image.}
          train_pairs:
            type: object
            default: {}
            additionalProperties: false
            description: One thread (the step has no parallel part). Rule train_pairs (zeta-matching of 2D and 3D descriptors).
            properties:
              mem_mb: {type: integer, minimum: 100, default: 8000, description: Memory in MB, base.}
              mem_mb_per_image: {type: number, minimum: 0, default: 8.0, description: Memory in MB added per image.}
              runtime: {type: integer, minimum: 1, default: 30, description: Run time limit in minutes, base.}
              runtime_per_image: {type: number, minimum: 0, default: 0.1, description: Minutes added per image.}
          train_matcher:
            type: object
            default: {}
            additionalProperties: false
            description: Rule train_matcher (the Random Forest Descriptor-Matcher).
            properties:
              threads: {type: [integer, "null"], minimum: 1, default: null, description: "Threads (null: resources.threads, else --cores)."}
              mem_mb: {type: integer, minimum: 100, default: 8000, description: Memory in MB, base.}
              mem_mb_per_image: {type: number, minimum: 0, default: 8.0, description: Memory in MB added per image.}
              runtime: {type: integer, minimum: 1, default: 60, description: Run time limit in minutes, base.}
              runtime_per_image: {type: number, minimum: 0, default: 0.5, description: Minutes added per image.}
          baseline_index:
            type: object
            default: {}
            additionalProperties: false
            description: One thread (the step has no parallel part). Rule baseline_index (the SfM baseline's retrieval index).
            properties:
              mem_mb: {type: integer, minimum: 100, default: 4000, description: Memory in MB, base.}
              mem_mb_per_image: {type: number, minimum: 0, default: 4.0, description: Memory in MB added per image.}
              runtime: {type: integer, minimum: 1, default: 15, description: Run time limit in minutes, base.}
              runtime_per_image: {type: number, minimum: 0, default: 0.05, description: Minutes added per image.}
          localize_chunk:
            type: object
            default: {}
            additionalProperties: false
            description: Rule localize_chunk (one chunk of queries, one method).
            properties:
              threads: {type: [integer, "null"], minimum: 1, default: null, description: "Threads (null: resources.threads, else --cores)."}
              mem_mb: {type: integer, minimum: 100, default: 6000, description: Memory in MB, base.}
              mem_mb_per_image: {type: number, minimum: 0, default: 0.0, description: Memory in MB added per image.}
              runtime: {type: integer, minimum: 1, default: 60, description: Run time limit in minutes, base.}
              runtime_per_image: {type: number, minimum: 0, default: 0.0, description: Minutes added per image.}
          refine_chunk:
            type: object
            default: {}
            additionalProperties: false
            description: "Rule refine_chunk (render-and-match refinement of one chunk; with refine.points sfm it holds the SfM baseline's index, as the baseline's localize_chunk jobs do)."
            properties:
              threads: {type: [integer, "null"], minimum: 1, default: null, description: "Threads (null: resources.threads, else --cores)."}
              mem_mb: {type: integer, minimum: 100, default: 6000, description: Memory in MB, base.}
              mem_mb_per_image: {type: number, minimum: 0, default: 0.0, description: Memory in MB added per image.}
              runtime: {type: integer, minimum: 1, default: 60, description: Run time limit in minutes, base.}
              runtime_per_image: {type: number, minimum: 0, default: 0.0, description: Minutes added per image.}
      synthetic:
        type: object
        default: {}
        additionalProperties: false
        description: The embedded synthetic street-corner scene (format `synthetic`).
        properties:
          n_train: {type: integer, minimum: 2, default: 72, description: Images on the train trajectory.}
          n_query: {type: integer, minimum: 1, default: 18, description: Images on the query trajectory.}
          width: {type: integer, minimum: 32, default: 640, description: Image width in pixels.}
          height: {type: integer, minimum: 32, default: 480, description: Image height in pixels.}
          focal: {type: number, exclusiveMinimum: 0, default: 525.0, description: Focal length in pixels.}
          noise_sigma: {type: number, minimum: 0, default: 2.0, description: Gaussian sensor noise in grey levels (0-255).}
          jpeg_quality: {type: integer, minimum: 1, maximum: 100, default: 90, description: JPEG quality of the rendered images.}
          scanner_points: {type: integer, minimum: 1000, default: 1000000, description: Points sampled on the mesh for scanner.ply per block of street.}
          texels_per_m: {type: number, exclusiveMinimum: 0, default: 100.0, description: Texture resolution in texels per metre.}
          blocks:
            type: integer
            minimum: 1
            default: 1
            description: >
              Blocks of street: 1 is the street corner; each further block continues the street
              32 m beyond facade A with a facade and furniture of its own, and the train and
              query paths spread over the whole street (n_train, n_query photos in all). Scale
              n_train and n_query with it to keep the photos' density (72 + 18 per block).

  dataset:
    type: object
    additionalProperties: false
    required: [format, source]
    properties:
      format:
        enum: [cambridge, 7scenes, colmap, bundler, strecha, middlebury, folder, photos, synthetic]
        description: How the files are laid out and what the poses mean (docs/datasets.md).
      description: {type: string, description: Free text shown in logs and reports.}
      source: {$ref: "#/$defs/source"}
      split: {$ref: "#/$defs/split", default: {}}
      scanner:
        type: string
        description: >
          A point cloud of the scene in the ground-truth frame (PLY, PCD, LAS/LAZ or E57),
          relative to the dataset root; becomes results/{dataset}/dataset/scanner.ply and, with
          dense.map_source scanner, the map instead of MVS.
      scan_units:
        enum: [m, cm, mm, ft, us_ft]
        description: >
          What the scan's coordinates (scanner, or format photos' scan.*) are in: ingestion
          scales them to metres. Not given, metres, and a scan whose 1-99 % extent exceeds
          5,000 units (millimetres, probably) or whose LAS header declares feet is refused;
          given, it is trusted over what the file declares.
      images:
        type: integer
        minimum: 1
        description: >
          About how many images (train + query) the dataset has, to size its jobs
          (params.resources) before it is ingested; once ingested, the ingested count is used.
      overrides:
        type: object
        default: {}
        description: >
          Stage parameters for this dataset only, same keys as `params` (checked against
          `params` without its defaults when the configuration is loaded).

  source:
    description: >
      Where the data comes from: path (a local folder), download (archives), both (the local
      folder where it exists, else the download), or generate (rendered by the workflow).
    type: object
    additionalProperties: false
    properties:
      path:
        type: string
        description: Local folder, absolute or relative to data_root.
      download:
        type: array
        minItems: 1
        description: Archives to fetch into resources/{dataset}/downloads/ and extract into resources/{dataset}/extracted/.
        items:
          type: object
          additionalProperties: false
          required: [url]
          properties:
            url: {type: string, pattern: "^(https?|file)://", description: Where the archive is.}
            sha256:
              type: [string, "null"]
              pattern: "^[0-9a-f]{64}$"
              default: null
              description: Expected SHA-256 of the archive; null skips the check.
            filename:
              type: string
              pattern: '^[^./\\\x00][^/\\\x00]*$'
              description: >
                Name to save as in resources/{dataset}/downloads/: not empty, not starting with
                `.`, without `/`, `\` or NUL; the downloads of a dataset need different names
                (ignoring case). Default the last component of the URL's path (without query);
                where that name is taken (by an explicit filename or an earlier download), `-`
                and the first 8 hex digits of the SHA-256 of the URL go before its archive
                suffix (data.zip -> data-1a2b3c4d.zip).
      root:
        type: string
        default: "."
        description: >
          Folder inside the extracted archives (download) or inside path that holds the
          dataset (relative; one that leaves it, absolute or through `..`, is refused). With
          both path and download it is the archives' (path is then the dataset folder
          itself, as extracted from them).
      nested:
        type: boolean
        default: false
        description: Also extract archives found inside the downloaded ones (7-Scenes' seq-XX.zip).
      generate:
        const: true
        description: The dataset is rendered by the workflow (format synthetic).
    oneOf:
      - anyOf: [{required: [path]}, {required: [download]}]
        not: {required: [generate]}
      - required: [generate]
        not: {anyOf: [{required: [path]}, {required: [download]}]}

  split:
    type: object
    additionalProperties: false
    properties:
      method:
        enum: [official, random, every_nth, list]
        default: official
        description: official = the format's split files; random = seeded random `fraction`; every_nth = every `step`-th image in sorted order from `offset`; list = names in `query_list`.
      fraction: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.1, description: Share of queries for method random.}
      step: {type: integer, minimum: 2, default: 5, description: Every step-th image is a query (method every_nth).}
      offset: {type: integer, minimum: 0, default: 0, description: Index of the first query (method every_nth).}
      query_list: {type: string, description: "File with one query image name per line (method list), relative to the dataset root."}
      stride:
        type: object
        default: {}
        additionalProperties: false
        description: Keep every k-th image of each split in sorted order (video datasets).
        properties:
          train: {type: integer, minimum: 1, default: 1, description: Stride over train images.}
          query: {type: integer, minimum: 1, default: 1, description: Stride over query images.}
