"""Reproducible faiss indices: the HNSW graph built on one thread with a seed (a parallel add
is order-dependent, hence not reproducible), and faiss's thread count set for a block. The
SfM baseline's index (descloc.localization.sfm_baseline) and the Descriptor-Matcher's
observation shortlist (descloc.matching.shortlist) use them."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import faiss
import numpy as np


@contextlib.contextmanager
def faiss_threads(n: int) -> Iterator[None]:
    """faiss's OpenMP thread count set to ``n`` for the block, then restored."""
    before = faiss.omp_get_max_threads()
    faiss.omp_set_num_threads(int(n))
    try:
        yield
    finally:
        faiss.omp_set_num_threads(before)


def seeded_hnsw(x: np.ndarray, *, m: int, ef_construction: int, seed: int) -> faiss.Index:
    """A faiss ``IndexHNSWFlat`` (L2, graph degree ``m``) over the float32 rows ``x``, built
    on one thread with ``seed``: the same rows and settings give the same index."""
    index = faiss.IndexHNSWFlat(x.shape[1], int(m))
    index.hnsw.efConstruction = int(ef_construction)
    index.hnsw.rng = faiss.RandomGenerator(int(seed))
    with faiss_threads(1):
        index.add(np.ascontiguousarray(x, dtype=np.float32))
    return index


__all__ = ["faiss_threads", "seeded_hnsw"]
