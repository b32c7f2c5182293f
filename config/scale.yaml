# The paper's datasets at their size, offline: the synthetic street grown to the photo counts of
# two of the paper's scenes. Not run by CI; docs/performance.md ("The paper's datasets at their
# size") says how each is run and what it measured.
#   shop_sized: Cambridge Shop Facade's 231 + 103 photos at its 1920x1080, a phone-like focal
#     length; exported as ShopFacade.zip and run through the unchanged `shopfacade` entry:
#       python tools/paper_formats.py --formats cambridge --source shop_sized \
#         --source-config config/scale.yaml --no-reference --also results/paper/table3.csv
#   hospital_sized: Old Hospital's 1,077 photos (895 + 182) at 640x480:
#       snakemake --cores 2 --configfile config/datasets.yaml config/scale.yaml \
#         -- results/hospital_sized/table.csv
# Both keep one block of street per 90 photos, as bench/bench_scale.py's family does.
datasets:
  shop_sized:
    format: synthetic
    description: The synthetic street at Shop Facade's size (231 + 103 photos, 1920x1080)
    source: {generate: true}
    split: {method: official}
    overrides:
      synthetic: {n_train: 231, n_query: 103, blocks: 4, width: 1920, height: 1080, focal: 1670.0}
  hospital_sized:
    format: synthetic
    description: The synthetic street at Old Hospital's size (895 + 182 photos, 640x480)
    source: {generate: true}
    split: {method: official}
    overrides:
      synthetic: {n_train: 895, n_query: 182, blocks: 12}
      # video frames in name order, as the oldhospital entry, with COLMAP's sequential
      # overlap (10) and 10 retrieved photos each (at 20 and 20, matching was 31,557 pairs);
      # global adjustments to convergence and by sparse Cholesky at any size; pairs need 30
      # verified matches (docs/performance.md: random matches between far photos)
      sparse: {matcher: sequential_retrieval, sequential_overlap: 10, retrieval_neighbours: 10,
               global_ba_tolerance: 1.0e-6, direct_solver_max_images: 2000, min_num_matches: 30}
      # the baseline's HNSW built at faiss's default beam (its one-thread build: 23.9 min at 80)
      localize: {sift_first_octave: 0, baseline: {ef_construction: 40}}  # first octave: as synthetic
