"""Rule download: descloc.steps.download.main."""

from descloc.steps.download import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    archive=sm.output.archive,
    log=sm.log[0],
)
