"""Rule train_pairs: descloc.steps.train_pairs.main."""

from descloc.steps.train_pairs import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    features=sm.input.features,
    model=sm.input.model,
    database=sm.input.database,
    split=sm.input.split,
    pairs=sm.output.pairs,
    report=sm.output.report,
    log=sm.log[0],
)
