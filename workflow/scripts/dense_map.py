"""Rule dense_map: descloc.steps.dense_map.main."""

from descloc.steps.dense_map import main

snakemake = snakemake  # noqa: F821  (injected by Snakemake)
sm = snakemake

main(
    sm.params.options,
    **dict(sm.input.items()),  # the MVS cloud's files or the scanner's (map_input)
    map=sm.output.map,
    report=sm.output.report,
    log=sm.log[0],
)
