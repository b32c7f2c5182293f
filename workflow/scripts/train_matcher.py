"""Adapter: rule train_matcher -> descloc.matching.matcher.run_train_matcher."""

from pathlib import Path

from descloc.matching.matcher import matcher_options, run_train_matcher
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="train_matcher", dataset=snakemake.wildcards.dataset):
    run_train_matcher(
        features_path=Path(snakemake.input.features),
        pairs_path=Path(snakemake.input.pairs),
        pairs_report=Path(snakemake.input.pairs_report),
        out=Path(snakemake.output.matcher),
        validation_out=Path(snakemake.output.validation),
        options=matcher_options(
            snakemake.params.params, seed=snakemake.params.seed, threads=snakemake.threads
        ),
    )
