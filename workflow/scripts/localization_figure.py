"""Rule localization_figure: descloc.steps.localization_figure.main."""

from descloc.steps.localization_figure import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    map=sm.input.map,
    poses=sm.input.poses,
    inliers=list(sm.input.inliers),
    errors=sm.input.errors,
    cameras=sm.input.cameras,
    images=sm.input.images,
    meta=sm.input.meta,
    model=sm.input.model,
    figure=sm.output.figure,
    log=sm.log[0],
)
