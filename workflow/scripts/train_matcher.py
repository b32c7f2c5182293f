"""Rule train_matcher: descloc.steps.train_matcher.main."""

from descloc.steps.train_matcher import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    features=sm.input.features,
    pairs=sm.input.pairs,
    pairs_report=sm.input.pairs_report,
    matcher=sm.output.matcher,
    validation=sm.output.validation,
    threads=sm.threads,
    log=sm.log[0],
)
