"""Rule dense_mvs: its step's main, given the rule's named inputs and outputs."""

from descloc.steps.dense_mvs import main

sm = snakemake  # noqa: F821  (injected by Snakemake)
main(
    sm.params.options,
    **sm.input,
    **sm.output,
    workspace=sm.params.workspace,
    threads=sm.threads,
    log=sm.log[0],
)
