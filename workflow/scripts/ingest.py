"""Rule ingest: its step's main, given the rule's named inputs and outputs."""

from descloc.steps.ingest import main

sm = snakemake  # noqa: F821  (injected by Snakemake)
main(sm.params.options, **sm.input, **sm.output, root=sm.params.root, log=sm.log[0])
