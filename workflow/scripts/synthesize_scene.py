"""Rule synthesize_scene: its step's main, given the rule's named inputs and outputs."""

from descloc.steps.synthesize_scene import main

sm = snakemake  # noqa: F821  (injected by Snakemake)
main(sm.params.options, **sm.input, **sm.output, threads=sm.threads, log=sm.log[0])
