"""Adapter: rule features3d -> descloc.keypoints3d.features.run_features3d."""

from pathlib import Path

from descloc.keypoints3d.features import features3d_options, run_features3d
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

wc = snakemake.wildcards
with step_logging(snakemake.log[0], step="features3d", dataset=wc.dataset):
    run_features3d(
        map_path=Path(snakemake.input.map),
        out=Path(snakemake.output.features),
        report_out=Path(snakemake.output.report),
        options=features3d_options(
            snakemake.params.params, detector=wc.detector, descriptor=wc.descriptor
        ),
    )
