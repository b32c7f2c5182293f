"""What each rule's ``params`` take of a dataset's configuration: the config keys a rule reads
(a change of the others does not re-run it). The workflow imports this at parse time, so it
imports nothing heavy: every ``snakemake`` command (a dry run, each SLURM job's own parse)
pays for what the Snakefile imports."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from descloc.paths import LOCALIZERS

# the keys of the config section dense that rule dense_mvs reads (descloc.mvs.dense) and
# those that rule dense_map reads (descloc.pointcloud.map_cloud); together, the whole section
DENSE_MVS_KEYS = ("backend", "mode", "max_image_size", "fusion", "stereo")
DENSE_MAP_KEYS = ("map_source", "sor_neighbors", "sor_std_ratio")

# the keys of the config section sparse that each localization rule reads: both methods
# extract the query's SIFT as the sparse stage does
SIFT_KEYS = ("max_image_size", "max_num_features")


def localize_params(params: Mapping[str, Any], method: str) -> dict[str, Any]:
    """What the localize_chunk job of ``method`` reads of a dataset's ``params``: the SIFT
    settings of section sparse and, of section localize, the baseline's subsection for the
    SfM baseline and everything else (but the chunk count) for the Descriptor-Matcher."""
    if method not in LOCALIZERS:
        raise ValueError(f"Unknown localization method: {method!r} (one of {LOCALIZERS})")
    lo = {k: v for k, v in params["localize"].items() if k != "chunks"}
    if method == "sfm_baseline":
        lo = {"baseline": lo["baseline"]}
    else:
        lo.pop("baseline")
    return {"sparse": {k: params["sparse"][k] for k in SIFT_KEYS}, "localize": lo}
