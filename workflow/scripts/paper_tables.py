"""Rule paper_tables: descloc.steps.paper_tables.main."""

from descloc.steps.paper_tables import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    tables=list(sm.input.tables),
    out=list(sm.output),
    log=sm.log[0],
)
