"""What each rule's ``params`` take of a dataset's configuration: the config keys a rule reads
(a change of the others does not re-run it; the localization methods' slices are their
registry entries', :mod:`descloc.localization.methods`). The workflow imports this at parse
time, so it imports nothing heavy: every ``snakemake`` command (a dry run, each SLURM job's
own parse) pays for what the Snakefile imports."""

from __future__ import annotations

# the keys of the config section dense that rule dense_mvs reads (descloc.mvs.dense) and
# those that rule dense_map reads (descloc.pointcloud.map_cloud); together, the whole section
DENSE_MVS_KEYS = ("backend", "mode", "max_image_size", "fusion", "stereo")
DENSE_MAP_KEYS = ("map_source", "sor_neighbors", "sor_std_ratio")
