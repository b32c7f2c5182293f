"""Adapter: rule localize_chunk -> descloc.localize.run_localize_chunk."""

from pathlib import Path

from descloc.localize import baseline_options, localize_options, run_localize_chunk
from descloc.logutil import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

wc, inp = snakemake.wildcards, snakemake.input
with step_logging(snakemake.log[0], step=f"localize {wc.method} {wc.chunk}", dataset=wc.dataset):
    params = snakemake.params.params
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
        options=localize_options(params, threads=snakemake.threads, seed=snakemake.params.seed),
        matcher_path=Path(inp.matcher) if "matcher" in inp.keys() else None,
        features_path=Path(inp.features) if "features" in inp.keys() else None,
        index_path=Path(inp.index) if "index" in inp.keys() else None,
        model_dir=Path(inp.model),
        baseline_options=baseline_options(
            params, threads=snakemake.threads, seed=snakemake.params.seed
        ),
    )
