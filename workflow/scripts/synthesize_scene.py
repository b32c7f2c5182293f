"""Rule synthesize_scene: descloc.steps.synthesize_scene.main."""

from descloc.steps.synthesize_scene import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    scene=sm.output.scene,
    log=sm.log[0],
)
