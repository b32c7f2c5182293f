"""Rule extract: descloc.steps.extract.main."""

from descloc.steps.extract import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    archives=list(sm.input.archives),
    extracted=sm.output.extracted,
    log=sm.log[0],
)
