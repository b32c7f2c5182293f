# CI: the synthetic scene end to end at a reduced size (24 train + 6 query images).
#   snakemake --cores 2 --configfile config/datasets.yaml config/ci.yaml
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
