"""Adapter: rule localization_figure -> descloc.figure.run_figure."""

from pathlib import Path

import pandas as pd

from descloc.figure import run_figure
from descloc.logutil import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="figure", dataset=snakemake.wildcards.dataset):
    e = pd.read_csv(snakemake.input.errors)
    e = e[(e.method == "descriptor_matcher") & e.registered.astype(bool)]
    run_figure(
        dataset_dir=Path(snakemake.input.split).parent,
        map_path=Path(snakemake.input.map),
        poses_csv=Path(snakemake.input.poses),
        inlier_files=[Path(p) for p in snakemake.input.inliers],
        errors={r.image: (r.position_error, r.rotation_error_deg) for r in e.itertuples()},
        out=Path(snakemake.output.figure),
    )
