"""Adapter: rule localize_chunk -> descloc.localization.localizers.run_localize_chunk."""

from pathlib import Path

from descloc.localization.localizers import (
    LocalizeOptions,
    baseline_options,
    localize_options,
    run_localize_chunk,
    sift_options,
)
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

wc, inp = snakemake.wildcards, snakemake.input
with step_logging(snakemake.log[0], step=f"localize {wc.method} {wc.chunk}", dataset=wc.dataset):
    params, threads, seed = snakemake.params.params, snakemake.threads, snakemake.params.seed
    dm = wc.method == "descriptor_matcher"  # each method gets only its own parameters
    run_localize_chunk(
        method=wc.method,
        split=Path(inp.split),
        cameras=Path(inp.cameras),
        meta=Path(inp.meta),
        images=Path(inp.images),
        chunk=int(wc.chunk),
        chunks=int(snakemake.params.chunks),
        out=Path(snakemake.output.chunk),
        inliers_out=Path(snakemake.output.inliers),
        options=localize_options(params, threads=threads, seed=seed)
        if dm
        else LocalizeOptions(sift=sift_options(params, threads=threads, seed=seed)),
        matcher_path=Path(inp.matcher) if dm else None,
        features_path=Path(inp.features) if dm else None,
        index_path=None if dm else Path(inp.index),
        model_dir=Path(inp.model),
        baseline_options=None if dm else baseline_options(params, threads=threads, seed=seed),
    )
