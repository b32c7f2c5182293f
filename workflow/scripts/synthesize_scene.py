"""Adapter: rule synthesize_scene -> descloc.synthetic.scene.generate_scene."""

from pathlib import Path

from descloc.synthetic.scene import SceneOptions, generate_scene
from descloc.utils.logs import step_logging

snakemake = snakemake  # noqa: F821  (injected by Snakemake)

with step_logging(snakemake.log[0], step="synthesize_scene", dataset=snakemake.wildcards.dataset):
    options = SceneOptions(seed=snakemake.params.seed, **snakemake.params.options)
    generate_scene(Path(snakemake.output.scene), options)
