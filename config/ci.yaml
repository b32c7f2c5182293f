# CI: the synthetic scene end to end at two reduced sizes.
#   snakemake --cores 2 --configfile config/datasets.yaml config/ci.yaml
# synthetic_ci (24 train + 6 query images, 640x480) is the reduced scene that CI runs as a
# user does and whose results it checks; synthetic_mini (12 + 4 at 320x240) is the smallest
# scene that the checks of a format or an executor need (the Cambridge archive, a folder
# without ground truth, SLURM, a killed and resumed run): each compares its run with
# synthetic_mini's own. docs/development.md says which check runs on which.
targets: [synthetic_ci]
datasets:
  synthetic_ci:
    format: synthetic
    description: The synthetic street corner, reduced for CI (24 train, 6 query images)
    source: {generate: true}
    split: {method: official}
    overrides:
      synthetic: {n_train: 24, n_query: 6, scanner_points: 200000}
      sparse: {max_num_features: 4096}
      localize: {sift_first_octave: 0}  # as the synthetic entry of config/datasets.yaml
      deterministic: true  # repeatable: two runs give the same errors.csv (.ci/run checks it)
  synthetic_mini:
    format: synthetic
    description: The synthetic street corner at 320x240 (12 train, 4 query images), for CI's format and executor checks
    source: {generate: true}
    split: {method: official}
    overrides:
      synthetic: {n_train: 12, n_query: 4, scanner_points: 100000, width: 320, height: 240, focal: 262.5}
      # the Cambridge and 7-Scenes entries' image pairs, so that the format check compares
      # runs that differ in the format alone (tools/paper_formats.py)
      sparse: {max_num_features: 4096, matcher: sequential_retrieval}
      localize: {sift_first_octave: 0}
      deterministic: true  # the runs compared with this one must give the same bytes
