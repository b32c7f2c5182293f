"""Rule baseline_index: descloc.steps.baseline_index.main."""

from descloc.steps.baseline_index import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    model=sm.input.model,
    database=sm.input.database,
    split=sm.input.split,
    index=sm.output.index,
    log=sm.log[0],
)
