"""Rule sparse: descloc.steps.sparse.main."""

from descloc.steps.sparse import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    split=sm.input.split,
    cameras=sm.input.cameras,
    gt_poses=sm.input.gt_poses,
    meta=sm.input.meta,
    images=sm.input.images,
    model=sm.output.model,
    database=sm.output.database,
    unregistered=sm.output.unregistered,
    alignment=sm.output.alignment,
    threads=sm.threads,
    log=sm.log[0],
)
