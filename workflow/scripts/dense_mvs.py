"""Rule dense_mvs: descloc.steps.dense_mvs.main."""

from descloc.steps.dense_mvs import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    model=sm.input.model,
    split=sm.input.split,
    images=sm.input.images,
    workspace=sm.params.workspace,
    fused=sm.output.fused,
    vis=sm.output.vis,
    fused_images=sm.output.fused_images,
    report=sm.output.report,
    threads=sm.threads,
    log=sm.log[0],
)
