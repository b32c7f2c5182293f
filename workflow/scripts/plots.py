"""Rule plots: descloc.steps.plots.main."""

from descloc.steps.plots import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    errors=sm.input.errors,
    map=sm.input.map,
    poses=list(sm.input.poses),
    split=sm.input.split,
    gt_poses=sm.input.gt_poses,
    meta=sm.input.meta,
    cumulative=sm.output.cumulative,
    top_view=sm.output.top_view,
    log=sm.log[0],
)
