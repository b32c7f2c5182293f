"""Rule localize_chunk: descloc.steps.localize_chunk.main."""

from descloc.steps.localize_chunk import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    **dict(sm.input.items()),  # the method's inputs (localize_input)
    chunk=sm.output.chunk,
    inliers=sm.output.inliers,
    threads=sm.threads,
    log=sm.log[0],
)
