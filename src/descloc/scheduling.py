"""What each heavy rule's jobs ask of a scheduler (threads, memory, run time, GPU), from the
config section ``resources`` (its keys and defaults: workflow/schemas/config.schema.yaml).

Snakemake's own scheduler reads them on one machine (a job waits until its threads and
``mem_mb`` fit in ``--cores`` and ``--resources``); a cluster executor turns them into the
job's request (``snakemake-executor-plugin-slurm``: ``--cpus-per-task``, ``--mem``, ``-t``,
``--gpus``). None of them changes a result.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from descloc.mvs.cuda import uses_cuda

# the rules with an entry in the section (the others are light: tables, figures, downloads)
HEAVY_RULES = (
    "synthesize_scene",
    "ingest",
    "sparse",
    "dense_mvs",
    "dense_map",
    "align_scan",
    "features3d",
    "train_pairs",
    "train_matcher",
    "baseline_index",
    "localize_chunk",
    "refine_chunk",
)


# the heavy rules whose steps run on one thread (their schema entries have no ``threads``)
SINGLE_THREADED = ("ingest", "dense_map", "train_pairs", "baseline_index")


def rule_threads(section: Mapping[str, Any], rule: str, cores: int | None) -> int:
    """Threads of ``rule``'s jobs: 1 for a single-threaded step; else its own ``threads``,
    else the section's ``threads``, else the run's ``cores`` (--cores; 1 where there is
    none, as in a dry run without it)."""
    if rule in SINGLE_THREADED:
        return 1
    own = section[rule]["threads"]
    if own is not None:
        return int(own)
    if section["threads"] is not None:
        return int(section["threads"])
    return int(cores) if cores else 1


def rule_resources(
    section: Mapping[str, Any], rule: str, images: int | None, *, gpu: bool | None = None
) -> dict[str, int]:
    """``mem_mb`` and ``runtime`` (minutes) of ``rule``'s jobs for a dataset of ``images``
    images (None: unknown, the base values); for a rule that may run on a GPU (``gpu`` not
    None), ``gpu``: 1 or 0 GPUs (the SLURM executor plugin's ``--gpus``)."""
    entry = section[rule]
    n = int(images or 0)
    out = {
        "mem_mb": int(math.ceil(entry["mem_mb"] + entry["mem_mb_per_image"] * n)),
        "runtime": int(math.ceil(entry["runtime"] + entry["runtime_per_image"] * n)),
    }
    if gpu is not None:
        out["gpu"] = int(gpu)
    return out


def image_count(
    meta: str | os.PathLike[str], dataset: Mapping[str, Any], params: Mapping[str, Any]
) -> int | None:
    """The images (train + query) a dataset's jobs are sized for: the synthetic scene's
    ``n_train + n_query``; else the ingested count in ``meta`` (dataset.json) once it exists;
    else the dataset's declared ``images``; else None (unknown)."""
    if dataset["format"] == "synthetic":
        return int(params["synthetic"]["n_train"]) + int(params["synthetic"]["n_query"])
    path = Path(meta)
    if path.is_file():
        try:
            return int(json.loads(path.read_text())["counts"]["images"])
        except (ValueError, KeyError, TypeError) as err:
            msg = f"{path}: no image count (counts.images) to size jobs: {err}"
            raise ValueError(msg) from err
    declared = dataset.get("images")
    return int(declared) if declared is not None else None


def mvs_uses_gpu(backend: str, has_cuda: bool) -> bool:
    """Whether rule dense_mvs asks for a GPU: where its stereo runs on CUDA
    (descloc.mvs.cuda.uses_cuda) as decided on the planning machine (a cluster whose login
    node has no CUDA but whose GPU nodes do: set ``dense.backend: cuda``)."""
    return uses_cuda(backend, has_cuda)


def planned_jobs(listing: str) -> list[dict[str, Any]]:
    """The jobs of a Snakemake dry run's listing (``snakemake -n``): for each, ``rule``,
    ``local`` (a localrule), ``wildcards`` (as listed, "" without), ``threads`` and
    ``resources`` (name -> value, as listed)."""
    jobs: list[dict[str, Any]] = []
    for line in listing.splitlines():
        head = re.match(r"^(local)?rule (\w+):", line)
        if head:
            jobs.append({"rule": head.group(2), "local": bool(head.group(1)), "wildcards": "",
                         "threads": 1, "resources": {}})  # fmt: skip
            continue
        if not jobs or not line.startswith("    "):
            continue
        key, _, value = line.strip().partition(": ")
        if key == "threads":
            jobs[-1]["threads"] = int(value)
        elif key == "wildcards":
            jobs[-1]["wildcards"] = value
        elif key == "resources":
            jobs[-1]["resources"] = dict(kv.split("=", 1) for kv in value.split(", "))
    return jobs


__all__ = [
    "HEAVY_RULES",
    "SINGLE_THREADED",
    "image_count",
    "mvs_uses_gpu",
    "planned_jobs",
    "rule_resources",
    "rule_threads",
]
