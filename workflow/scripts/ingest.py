"""Rule ingest: descloc.steps.ingest.main."""

from descloc.steps.ingest import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    source=sm.input.source,
    root=sm.params.root,
    split=sm.output.split,
    cameras=sm.output.cameras,
    gt_poses=sm.output.gt_poses,
    scanner=sm.output.scanner,
    images=sm.output.images,
    meta=sm.output.meta,
    log=sm.log[0],
)
