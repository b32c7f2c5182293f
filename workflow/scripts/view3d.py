"""Rule view3d: its step's main, given the rule's named inputs and outputs."""

from descloc.steps.view3d import main

sm = snakemake  # noqa: F821  (injected by Snakemake)
main(sm.params.options, **sm.input, **sm.output, log=sm.log[0])
