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
    default: 0
    description: Seed of every random choice (splits, scene, sampling, forests); same seed, same results.
  targets:
    type: array
    items: {type: string}
    default: [synthetic]
    description: Datasets the default target (`snakemake` with no target) builds.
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
      ingest:
        type: object
        default: {}
        additionalProperties: false
        properties:
          link_images:
            type: boolean
            default: true
            description: Put symbolic links (true) or copies (false) of the images in results/{dataset}/dataset/images/.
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
          scanner_points: {type: integer, minimum: 1000, default: 1000000, description: Points sampled on the mesh for scanner.ply.}
          texels_per_m: {type: number, exclusiveMinimum: 0, default: 100.0, description: Texture resolution in texels per metre.}

  dataset:
    type: object
    additionalProperties: false
    required: [format, source]
    properties:
      format:
        enum: [cambridge, 7scenes, colmap, bundler, strecha, middlebury, folder, synthetic]
        description: How the files are laid out and what the poses mean (SPEC.md section 5).
      description: {type: string, description: Free text shown in logs and reports.}
      source: {$ref: "#/$defs/source"}
      split: {$ref: "#/$defs/split", default: {}}
      overrides:
        type: object
        default: {}
        description: >
          Stage parameters for this dataset only, same keys as `params` (checked against
          `params` without its defaults when the configuration is loaded).

  source:
    description: Where the data comes from; exactly one of path, download, generate.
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
            filename: {type: string, pattern: "^[^/]+$", description: Name to save as (default the URL's last component).}
      root:
        type: string
        default: "."
        description: Folder inside the extracted archives (download) or inside path that holds the dataset.
      nested:
        type: boolean
        default: false
        description: Also extract archives found inside the downloaded ones (7-Scenes' seq-XX.zip).
      generate:
        const: true
        description: The dataset is rendered by the workflow (format synthetic).
    oneOf:
      - required: [path]
        not: {anyOf: [{required: [download]}, {required: [generate]}]}
      - required: [download]
        not: {anyOf: [{required: [path]}, {required: [generate]}]}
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
