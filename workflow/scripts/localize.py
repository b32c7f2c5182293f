"""Rule localize: descloc.steps.localize.main."""

from descloc.steps.localize import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    chunks=list(sm.input.chunks),
    poses=sm.output.poses,
    details=sm.output.details,
    log=sm.log[0],
)
