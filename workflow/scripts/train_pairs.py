"""Adapter: rule train_pairs -> descloc.matching.zeta_pairs.run_pairs."""

from pathlib import Path

from descloc.matching.zeta_pairs import pairs_options, run_pairs
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="train_pairs", dataset=snakemake.wildcards.dataset):
    run_pairs(
        features_path=Path(snakemake.input.features),
        model_dir=Path(snakemake.input.model),
        database=Path(snakemake.input.database),
        split=Path(snakemake.input.split),
        out=Path(snakemake.output.pairs),
        report_out=Path(snakemake.output.report),
        options=pairs_options(snakemake.params.params, seed=snakemake.params.seed),
    )
