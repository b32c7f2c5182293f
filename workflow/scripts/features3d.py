"""Rule features3d: descloc.steps.features3d.main."""

from descloc.steps.features3d import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    map=sm.input.map,
    features=sm.output.features,
    report=sm.output.report,
    log=sm.log[0],
)
