"""Rule evaluate: descloc.steps.evaluate.main."""

from descloc.steps.evaluate import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    poses=list(sm.input.poses),
    split=sm.input.split,
    gt_poses=sm.input.gt_poses,
    meta=sm.input.meta,
    errors=sm.output.errors,
    table=sm.output.table,
    table_all=sm.output.table_all,
    log=sm.log[0],
)
