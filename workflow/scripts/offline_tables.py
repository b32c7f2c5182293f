"""Rule offline_tables: descloc.steps.offline_tables.main."""

from descloc.steps.offline_tables import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    tables=list(sm.input.tables),
    out=list(sm.output),
    log=sm.log[0],
)
