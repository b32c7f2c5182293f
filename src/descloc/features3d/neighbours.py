"""Radius neighbourhoods for the PCL ports (definitions: docs/pcl_algorithms.md).

PCL's radius searches are FLANN's: a point is a neighbour when its squared float32 distance
``dx*dx + dy*dy + dz*dz`` is strictly below ``float32(r*r)`` (:func:`flann_radius_sq`,
:func:`squared_norms_f32`). The ports read neighbourhoods in three layouts; each fixes the order
in which a port accumulates over a neighbourhood, and the results' last bits depend on that
order, so the layouts are not merged into one:

* :func:`sorted_neighbourhoods`: padded (n, kmax) rows in ascending float32 distance under
  FLANN's test. 3D SIFT's scale space sums in that order in float32, as PCL's loop does.
* :func:`ball_neighbourhoods`: padded (n, kmax) rows of scipy's float64 ball (radius
  ``r (1 + 1e-12)``), in scipy's order. The intensity gradient and RIFT sum along the rows in
  float64, so the chunking (hence the padded width) stays :func:`padded_chunks`'.
* :class:`RadiusSearch`: the pairs of a chunk of queries in CSR layout (:class:`Group`), from
  dual-tree queries, under FLANN's test. Harris 3D sums them in float64 per query.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

F32 = np.float32
PADDED_CHUNK_ENTRIES = 2_000_000  # entries of a padded neighbour matrix per chunk (memory)
PAIR_CHUNK_ENTRIES = 1_000_000  # neighbour pairs per RadiusSearch chunk (memory)
SDM_BLOCK_ENTRIES = 65_536  # pairs per dual-tree query block (small blocks are faster)
SDM_MAX_ROWS = 1024
CHUNK_MAX_ROWS = 1 << 16  # queries per chunk (row ids fit uint16)
PAIR_CACHE_BYTES = 512 << 20  # neighbourhoods of the whole cloud are reused below this size


_WORKERS: ContextVar[int] = ContextVar("kdtree_workers", default=1)


@contextmanager
def kdtree_workers(n: int) -> Iterator[None]:
    """Within the block, the KD-tree queries of the 3D feature ports run on ``n`` threads
    (scipy's ``workers``: the queries are split between threads, each answered as on one, so
    the results do not depend on ``n``)."""
    if n < 1:
        raise ValueError(f"kdtree_workers: n must be >= 1, got {n}")
    token = _WORKERS.set(int(n))
    try:
        yield
    finally:
        _WORKERS.reset(token)


def workers() -> int:
    """Threads of a KD-tree query here (:func:`kdtree_workers`; 1 outside it)."""
    return _WORKERS.get()


# ---------------------------------------------------------------------------- FLANN's test


def flann_radius_sq(radius: float) -> np.float32:
    """FLANN's squared radius: ``float32(r) * float32(r)`` rounded to float32 (PCL:
    ``static_cast<float>(radius * radius)``; the double product of two floats is exact)."""
    r = float(F32(radius))
    return F32(r * r)


def squared_norms_f32(diff: np.ndarray) -> np.ndarray:
    """(...,) float32 ``dx*dx + dy*dy + dz*dz`` of (..., 3) float32 offsets, in FLANN's order."""
    return diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1] + diff[..., 2] * diff[..., 2]


# ---------------------------------------------------------------------------- padded layouts


def padded_chunks(counts: np.ndarray) -> list[tuple[int, int]]:
    """Split query indices into ranges [a, b) whose padded neighbour matrix (rows times the
    largest count) stays within ``PADDED_CHUNK_ENTRIES``."""
    out, start, n = [], 0, counts.size
    while start < n:
        end = start + 1
        kmax = int(counts[start])
        while end < n and max(kmax, int(counts[end])) * (end + 1 - start) <= PADDED_CHUNK_ENTRIES:
            kmax = max(kmax, int(counts[end]))
            end += 1
        out.append((start, end))
        start = end
    return out


def _sorted_rows(
    tree: cKDTree, pts: np.ndarray, q: np.ndarray, radius: float, kmax: int
) -> tuple[np.ndarray, np.ndarray]:
    """Padded neighbour indices and float32 squared distances, ascending; pad: idx -1, d2 inf."""
    r32 = F32(radius)
    _, nn = tree.query(
        q.astype(np.float64),
        k=max(kmax, 1),
        distance_upper_bound=float(r32) * 1.0001,
        workers=workers(),
    )
    nn = nn.reshape(q.shape[0], -1)
    valid = nn < pts.shape[0]
    safe = np.where(valid, nn, 0)
    d2 = squared_norms_f32(pts[safe] - q[:, None, :])
    valid &= d2 < flann_radius_sq(radius)
    d2 = np.where(valid, d2, F32(np.inf)).astype(F32)
    o = np.argsort(d2, axis=1, kind="stable")
    d2 = np.take_along_axis(d2, o, axis=1)
    nn = np.where(np.isfinite(d2), np.take_along_axis(safe, o, axis=1), -1)
    return nn, d2


def sorted_neighbourhoods(
    tree: cKDTree, pts: np.ndarray, radius: float
) -> Iterator[tuple[int, int, np.ndarray, np.ndarray]]:
    """FLANN radius neighbourhoods of the (N, 3) float32 ``pts`` themselves (``tree``: their
    KD-tree), chunk by chunk: (a, b, nn, d2) with (b - a, kmax) neighbour indices and float32
    squared distances in ascending order, padded with index -1 and distance inf."""
    counts = np.asarray(
        tree.query_ball_point(
            pts.astype(np.float64),
            float(F32(radius)) * 1.0001,
            return_length=True,
            workers=workers(),
        )
    )
    for a, b in padded_chunks(counts):
        nn, d2 = _sorted_rows(tree, pts, pts[a:b], radius, int(counts[a:b].max()))
        yield a, b, nn, d2


def ball_neighbourhoods(
    tree: cKDTree, q: np.ndarray, radius: float
) -> Iterator[tuple[int, int, np.ndarray, np.ndarray, np.ndarray]]:
    """scipy's float64 radius neighbourhoods of the (M, 3) float64 queries ``q`` among the
    tree's points, chunk by chunk: (a, b, dist, valid, safe), each (b - a, kmax), with the
    distances, which entries are neighbours, and the neighbour indices (0 where not valid)."""
    counts = np.asarray(tree.query_ball_point(q, radius, return_length=True, workers=workers()))
    for a, b in padded_chunks(np.maximum(counts, 1)):
        kmax = max(int(counts[a:b].max()), 1)
        dist, nn = tree.query(
            q[a:b], k=kmax, distance_upper_bound=radius * (1 + 1e-12), workers=workers()
        )
        dist, nn = dist.reshape(b - a, -1), nn.reshape(b - a, -1)
        valid = nn < tree.n
        yield a, b, dist, valid, np.where(valid, nn, 0)


# ---------------------------------------------------------------------------- CSR layout


@dataclass(frozen=True, slots=True)
class Group:
    """Radius neighbourhoods of a chunk of queries, grouped by query (CSR layout)."""

    idx: np.ndarray  # (m,) query indices
    counts: np.ndarray  # (m,) neighbours of each query
    starts: np.ndarray  # (m,) offset of each query's neighbours in j
    j: np.ndarray  # (E,) neighbour indices into the search's points

    @property
    def nbytes(self) -> int:
        return self.idx.nbytes + self.counts.nbytes + self.starts.nbytes + self.j.nbytes

    def rows(self) -> np.ndarray:
        """The query row (0..m-1) of each pair."""
        return np.repeat(np.arange(self.idx.size), self.counts)

    def _reduce(self, ufunc: np.ufunc, values: np.ndarray, dtype: type) -> np.ndarray:
        out = np.zeros(self.idx.size, dtype=dtype)
        full = self.counts > 0
        if full.all():
            return ufunc.reduceat(values, self.starts, dtype=dtype)
        if values.size:
            # empty rows own no pairs, so each non-empty row's segment ends at the next one
            out[full] = ufunc.reduceat(values, self.starts[full], dtype=dtype)
        return out

    def sum(self, values: np.ndarray) -> np.ndarray:
        """Per-query float64 sums of per-pair values (0 for an empty neighbourhood)."""
        return self._reduce(np.add, values, np.float64)

    def any(self, flags: np.ndarray) -> np.ndarray:
        """Per-query logical or of per-pair flags."""
        return self._reduce(np.logical_or, flags, bool)


class RadiusSearch:
    """FLANN-style radius search over the finite points of a cloud.

    The points are kept in Morton (Z-curve) order so that chunks of queries and their
    neighbours are spatially coherent. Each small block of queries gets its own tree and one
    dual-tree ``sparse_distance_matrix`` against the cloud's tree (chosen over per-point k-NN
    or ball queries for speed: docs/performance.md); blocks are gathered into chunks of about
    ``PAIR_CHUNK_ENTRIES`` pairs. FLANN's test is then applied exactly, recomputed in float32
    only for the pairs whose float64 distance is within 1e-5 of the radius.
    """

    def __init__(self, pts32: np.ndarray) -> None:
        self.order = morton_order(pts32)  # internal index -> index into pts32
        self.pts = np.ascontiguousarray(pts32[self.order], dtype=F32)
        self.tree = cKDTree(self.pts.astype(np.float64))
        self.jtype = np.int32 if self.pts.shape[0] < 2**31 else np.int64

    def groups(self, q: np.ndarray, radius: float, *, ordered: bool = False) -> Iterator[Group]:
        """Neighbourhoods of the query positions, chunk by chunk (``ordered``: q is already in
        a spatially coherent order, e.g. a subset of ``self.pts``)."""
        q32 = np.ascontiguousarray(q, dtype=F32).reshape(-1, 3)
        nq = q32.shape[0]
        if nq == 0:
            return
        r2 = flann_radius_sq(radius)
        r2_lo, r2_hi = float(r2) * (1 - 1e-5), float(r2) * (1 + 1e-5)
        order = np.arange(nq) if ordered else morton_order(q32)
        a, block = 0, 64  # small first block: its pair count sets the block size
        while a < nq:
            parts_i, parts_j, parts_v, total, b = [], [], [], 0, a
            while b < nq and total < PAIR_CHUNK_ENTRIES and b - a < CHUNK_MAX_ROWS:
                e = min(nq, b + block, a + CHUNK_MAX_ROWS)
                pairs = cKDTree(q32[order[b:e]].astype(np.float64)).sparse_distance_matrix(
                    self.tree, math.sqrt(r2_hi), output_type="ndarray"
                )
                parts_i.append(pairs["i"] + (b - a))
                parts_j.append(pairs["j"])
                parts_v.append(pairs["v"])
                total += pairs.size
                per_row = max(pairs.size / (e - b), 1.0)
                block = int(min(max(SDM_BLOCK_ENTRIES / per_row, 16), SDM_MAX_ROWS))
                b = e
            idx = order[a:b]
            i, j, v = (np.concatenate(x) for x in (parts_i, parts_j, parts_v))
            v2 = v * v
            inside = v2 < r2_lo
            edge = np.flatnonzero(~inside)
            if edge.size:
                inside[edge] = squared_norms_f32(self.pts[j[edge]] - q32[idx[i[edge]]]) < r2
            i, j = i[inside], j[inside]
            o = np.argsort(i.astype(np.uint16), kind="stable")  # radix sort: b - a <= 2**16
            counts = np.bincount(i, minlength=b - a)
            yield Group(idx, counts, np.cumsum(counts) - counts, j[o].astype(self.jtype))
            a = b


class SelfNeighbourhoods:
    """Radius neighbourhoods of all the search's own points; kept for reuse when they fit."""

    def __init__(self, search: RadiusSearch, radius: float) -> None:
        self.search = search
        self.radius = radius
        self.cache: list[Group] | None = None

    def __iter__(self) -> Iterator[Group]:
        if self.cache is not None:
            yield from self.cache
            return
        kept: list[Group] | None = []
        used = 0
        for g in self.search.groups(self.search.pts, self.radius, ordered=True):
            if kept is not None:
                used += g.nbytes
                if used <= PAIR_CACHE_BYTES:
                    kept.append(g)
                else:
                    kept = None
            yield g
        self.cache = kept


def morton_order(p: np.ndarray) -> np.ndarray:
    """Indices sorting (N, 3) points along a 3D Z-order curve (21 bits per axis)."""
    if p.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    lo = p.min(axis=0).astype(np.float64)
    span = max(float((p.max(axis=0) - lo).max()), 1e-30)
    cell = np.clip(((p - lo) / span * ((1 << 21) - 1)).astype(np.int64), 0, (1 << 21) - 1)
    code = np.zeros(p.shape[0], dtype=np.uint64)
    for axis in range(3):
        v = cell[:, axis].astype(np.uint64)
        v = (v | (v << np.uint64(32))) & np.uint64(0x1F00000000FFFF)
        v = (v | (v << np.uint64(16))) & np.uint64(0x1F0000FF0000FF)
        v = (v | (v << np.uint64(8))) & np.uint64(0x100F00F00F00F00F)
        v = (v | (v << np.uint64(4))) & np.uint64(0x10C30C30C30C30C3)
        v = (v | (v << np.uint64(2))) & np.uint64(0x1249249249249249)
        code |= v << np.uint64(axis)
    return np.argsort(code, kind="stable")


__all__ = [
    "Group",
    "RadiusSearch",
    "SelfNeighbourhoods",
    "ball_neighbourhoods",
    "flann_radius_sq",
    "morton_order",
    "padded_chunks",
    "sorted_neighbourhoods",
    "squared_norms_f32",
]
