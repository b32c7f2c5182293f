# Datasets and stage parameters. Defaults and descriptions of every key are in
# workflow/schemas/config.schema.yaml. Add your own dataset with
#   snakemake --cores 2 --configfile my.yaml -- results/mydata/dataset/dataset.json
# where my.yaml has a `datasets:` mapping like the entries below.

data_root: ../shared/data  # local datasets' source.path is relative to this
seed: 0
targets: [synthetic]  # what `snakemake` with no target builds

datasets:
  # ---- embedded default: rendered by the workflow, exact metric ground truth ----
  synthetic:
    format: synthetic
    description: Street corner rendered by ray casting (two facades, ground, pillars, boxes, doorway)
    source: {generate: true}
    split: {method: official}  # a train and a query trajectory
    # the Descriptor-Matcher's query SIFT without the doubled image: 2.4x faster per query and
    # more accurate here (0.043 -> 0.031 m median, one trained matcher; on herzjesu25 it was
    # less accurate, 11.3 -> 14.0 mm, so the default stays the sparse stage's): docs/method.md
    overrides: {localize: {sift_first_octave: 0}}
  synthetic_scanner:
    format: synthetic
    description: The same scene, with its laser-scanner cloud as the map instead of MVS
    source: {generate: true}
    split: {method: official}
    overrides: {dense: {map_source: scanner}}

  # ---- real data: a local copy under data_root (../shared/data) where present, else downloaded ----
  herzjesu25:
    format: strecha
    description: Strecha Herz-Jesus-P25 (25 images, 3072x2048, metric laser-scan frame)
    images: 25  # train + query, to size its jobs before ingestion
    source:  # the local copy where data_root has one, else openMVG's redistribution
      path: strecha/Herz-Jesus-P25
      download:
        - url: "https://github.com/openMVG/SfM_quality_evaluation/archive/e2772f8163e7a945f87557949c7d3afd520b7351.zip"
          filename: SfM_quality_evaluation.zip
      root: SfM_quality_evaluation-e2772f8163e7a945f87557949c7d3afd520b7351/Benchmarking_Camera_Calibration_2008/Herz-Jesus-P25
    split: {method: every_nth, step: 5, offset: 0}
  templering:
    format: middlebury
    description: Middlebury templeRing (47 images, 640x480)
    images: 47  # train + query, to size its jobs before ingestion
    source:  # the local copy where data_root has one, else Middlebury's archive
      path: middlebury/templeRing
      download: [{url: "https://vision.middlebury.edu/mview/data/data/templeRing.zip"}]
      root: templeRing
    split: {method: every_nth, step: 5, offset: 0}

  # ---- the paper's datasets (downloaded into resources/) ----
  southbuilding:
    format: colmap
    description: COLMAP's South Building (128 images, no metric ground truth; COLMAP's model is the reference)
    images: 128  # train + query, to size its jobs before ingestion
    source:
      download: [{url: "https://demuc.de/colmap/datasets/south-building.zip"}]
      root: south-building
    split: {method: random, fraction: 0.1}
  notredame:
    format: bundler
    description: Photo Tourism Notre Dame (Bundler reconstruction is the reference; model units)
    images: 715  # train + query, to size its jobs before ingestion
    source:
      download: [{url: "http://phototour.cs.washington.edu/datasets/NotreDame.zip"}]
      root: NotreDame
    split: {method: random, fraction: 0.1}
  shopfacade:
    format: cambridge
    description: Cambridge Landmarks Shop Facade (official split, 103 queries)
    images: 334  # train + query, to size its jobs before ingestion
    source:
      download: [{url: "https://www.repository.cam.ac.uk/bitstream/handle/1810/251336/ShopFacade.zip"}]
      root: ShopFacade
    split: {method: official}
    overrides: {sparse: {matcher: sequential_retrieval}}  # video: frames in name order (docs/method.md)
  oldhospital:
    format: cambridge
    description: Cambridge Landmarks Old Hospital (official split, 182 queries)
    images: 1077  # train + query, to size its jobs before ingestion
    source:
      download: [{url: "https://www.repository.cam.ac.uk/bitstream/handle/1810/251340/OldHospital.zip"}]
      root: OldHospital
    split: {method: official}
    overrides: {sparse: {matcher: sequential_retrieval}}  # video: frames in name order (docs/method.md)
  heads:
    format: 7scenes
    description: 7-Scenes Heads (train seq-02, test seq-01)
    images: 200  # train + query, to size its jobs before ingestion
    source:
      download: [{url: "http://download.microsoft.com/download/2/8/5/28564B23-0828-408F-8631-23B1EFF1DAC8/heads.zip"}]
      root: heads
      nested: true
    split: {method: official, stride: {train: 10, query: 10}}
    overrides: {sparse: {matcher: sequential_retrieval}}  # video: frames in name order (docs/method.md)
  fire:
    format: 7scenes
    description: 7-Scenes Fire (train seq-01,02, test seq-03,04)
    images: 400  # train + query, to size its jobs before ingestion
    source:
      download: [{url: "http://download.microsoft.com/download/2/8/5/28564B23-0828-408F-8631-23B1EFF1DAC8/fire.zip"}]
      root: fire
      nested: true
    split: {method: official, stride: {train: 10, query: 10}}
    overrides: {sparse: {matcher: sequential_retrieval}}  # video: frames in name order (docs/method.md)
  pumpkin:
    format: 7scenes
    description: 7-Scenes Pumpkin (train seq-02,03,06,08, test seq-01,07)
    images: 600  # train + query, to size its jobs before ingestion
    source:
      download: [{url: "http://download.microsoft.com/download/2/8/5/28564B23-0828-408F-8631-23B1EFF1DAC8/pumpkin.zip"}]
      root: pumpkin
      nested: true
    split: {method: official, stride: {train: 10, query: 10}}
    overrides: {sparse: {matcher: sequential_retrieval}}  # video: frames in name order (docs/method.md)
