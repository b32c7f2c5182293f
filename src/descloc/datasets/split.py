"""Train/query split policies (docs/evaluation.md) and the frame stride for video datasets."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from descloc.data import SPLITS, ImageRecord, records_in
from descloc.errors import InputError, MissingInputError

logger = logging.getLogger(__name__)

SplitMethod = Literal["official", "random", "every_nth", "list"]


@dataclass(kw_only=True)
class SplitOptions:
    """How a dataset's images are divided into train and query."""

    method: SplitMethod = "official"  # official: the format's own split files
    fraction: float = 0.1  # random: share of images that become queries
    step: int = 5  # every_nth: every step-th image (sorted by name) is a query ...
    offset: int = 0  # ... starting at this index
    query_list: Path | None = None  # list: a text file with one query image name per line
    stride: dict[str, int] = field(default_factory=lambda: {"train": 1, "query": 1})
    # stride: keep every k-th image of each split (sorted by name), for video datasets


def assign_split(
    images: list[ImageRecord], options: SplitOptions, *, seed: int, dataset: str
) -> list[ImageRecord]:
    """Set ``split`` on every image by ``options``, then apply the frame stride.

    Images dropped by the stride are removed from the returned list. ``random`` draws its
    queries only among images with ground truth when some have it (a query without ground
    truth cannot be evaluated).
    """
    images = sorted(images, key=lambda r: r.name)
    method = options.method
    if method == "official":
        missing = [r.name for r in images if r.split is None]
        if missing:
            raise InputError(
                f"Dataset {dataset!r}: split method 'official' but {len(missing)} images have "
                f"no official split (e.g. {missing[0]!r}); this format needs "
                "split.method random, every_nth or list"
            )
    elif method == "random":
        if not 0.0 < options.fraction < 1.0:
            raise InputError(f"Dataset {dataset!r}: split.fraction must be in (0, 1)")
        candidates = [i for i, r in enumerate(images) if r.cam_from_world is not None]
        if not candidates:
            candidates = list(range(len(images)))
        n_query = max(1, round(options.fraction * len(images)))
        n_query = min(n_query, len(candidates) - 1)
        rng = np.random.default_rng(seed)
        chosen = set(rng.choice(candidates, size=n_query, replace=False).tolist())
        for i, r in enumerate(images):
            r.split = "query" if i in chosen else "train"
    elif method == "every_nth":
        if options.step < 2:
            raise InputError(f"Dataset {dataset!r}: split.step must be at least 2")
        for i, r in enumerate(images):
            is_query = i >= options.offset and (i - options.offset) % options.step == 0
            r.split = "query" if is_query else "train"
    elif method == "list":
        if options.query_list is None:
            raise InputError(f"Dataset {dataset!r}: split.method 'list' needs split.query_list")
        path = Path(options.query_list)
        if not path.is_file():
            raise MissingInputError(f"Dataset {dataset!r}: no query list at {path}")
        wanted = {ln.strip() for ln in path.read_text().splitlines() if ln.strip()}
        names = {r.name for r in images}
        unknown = sorted(wanted - names)
        if unknown:
            raise InputError(
                f"Dataset {dataset!r}: {path} names {len(unknown)} images not in the dataset "
                f"(e.g. {unknown[0]!r})"
            )
        for r in images:
            r.split = "query" if r.name in wanted else "train"
    else:
        raise InputError(f"Unknown split method: {method}")

    kept: list[ImageRecord] = []
    for split in SPLITS:
        k = int(options.stride.get(split, 1))
        if k < 1:
            raise InputError(f"Dataset {dataset!r}: split.stride.{split} must be >= 1")
        kept.extend(records_in(images, split)[::k])
    kept.sort(key=lambda r: r.name)
    n_query = len(records_in(kept, "query"))
    if n_query == 0 or n_query == len(kept):
        raise InputError(
            f"Dataset {dataset!r}: the split leaves {len(kept) - n_query} train and "
            f"{n_query} query images; both must be non-empty"
        )
    logger.info(
        "dataset %s: split %s -> %d train, %d query", dataset, method, len(kept) - n_query, n_query
    )
    return kept
