"""The trained Random Forest, flattened for query-time scoring of candidate pairs.

scikit-learn's ``predict_proba`` needs the pairs materialised as rows [3D descriptor,
2D descriptor] (640 bytes each) and walks every tree over all rows, one tree per thread, so at
query time it is memory-bound (measured: docs/performance.md).
:class:`CompiledForest` holds the same trees as flat arrays (breadth-first, the two children of
a node side by side) and a Numba kernel walks all trees for one pair at a time, reading the 3D
descriptor and the 2D descriptor in place, in parallel over the 2D features. The result equals
``predict_proba(...)[:, 1]`` up to the order of the float64 sum over trees (tested).

The kernel is compiled on first use (cached on disk by Numba); :meth:`CompiledForest.warm_up`
does that before any timed query."""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

# OpenMP (as faiss and scikit-learn use), else Numba's own work queue, before TBB (an old TBB
# only warns)
numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]


def _flatten_tree(tree: Any, positive: int) -> tuple[np.ndarray, ...]:
    """One sklearn tree, relabelled breadth-first so that right child = left child + 1.

    Returns per node: feature (int32), threshold (float64), first child (int32, tree-local)
    and the positive-class probability (float64, meaningful at leaves). A leaf points to
    itself with threshold +inf, so a walk of ``max_depth`` steps ends on the leaf whatever the
    leaf's depth."""
    t = tree.tree_
    left, right = t.children_left, t.children_right
    order = [0]
    new_id = {0: 0}
    for node in order:  # breadth-first; children get consecutive ids
        if left[node] >= 0:
            for child in (left[node], right[node]):
                new_id[child] = len(order)
                order.append(child)
    old = np.asarray(order)
    is_leaf = left[old] < 0
    value = t.value[old, 0, :].astype(np.float64)
    total = value.sum(axis=1)
    proba = np.where(is_leaf, value[:, positive] / np.where(total > 0, total, 1.0), 0.0)
    feature = np.where(is_leaf, 0, t.feature[old]).astype(np.int32)
    threshold = np.where(is_leaf, np.inf, t.threshold[old]).astype(np.float64)
    first = np.arange(old.size, dtype=np.int32)  # leaves: themselves
    inner = np.flatnonzero(~is_leaf)
    first[inner] = [new_id[c] for c in left[old[inner]]]
    return feature, threshold, first, proba


LANES = 32  # pairs walked through a tree in lockstep (independent loads overlap)


@numba.njit(inline="always", nogil=True)
def _score_feature(
    j, feature, threshold, first, proba, roots, depth, flat, n3, off2, cand, early, out
):  # noqa: ANN001, E501
    """out[j, c] = mean over trees of the leaf probability of pair (2D j, 3D cand[j, c]).

    ``flat`` is [3D descriptors (K, n3) raveled, 2D descriptors (N, 128) raveled]; a pair's
    feature f is flat[k * n3 + f] for f < n3, else flat[off2 + j * 128 + f - n3]. Each tree is
    walked for LANES pairs at once, ``depth`` steps each, without data-dependent branches;
    with ``early`` (a constant of the caller, so that each kernel compiles its own loop), a
    tree's walk of the LANES pairs stops once none of them moved (all are at leaves, which
    point to themselves)."""
    ell = cand.shape[1]
    trees = roots.size
    node = np.empty(LANES, np.int64)
    base = np.empty(LANES, np.int64)
    acc = np.empty(LANES, np.float64)
    base2 = off2 + j * 128 - n3
    for c0 in range(0, ell, LANES):
        g = min(LANES, ell - c0)
        for q in range(g):
            base[q] = cand[j, c0 + q] * n3
            acc[q] = 0.0
        for t in range(trees):
            for q in range(g):
                node[q] = roots[t]
            for _ in range(depth[t]):
                moved = 0
                for q in range(g):
                    v = node[q]
                    f = feature[v]
                    i = base[q] + f if f < n3 else base2 + f
                    w = first[v] + (flat[i] > threshold[v])
                    if early:
                        moved |= w ^ v
                    node[q] = w
                if early and moved == 0:
                    break
            for q in range(g):
                acc[q] += proba[node[q]]
        for q in range(g):
            out[j, c0 + q] = acc[q] / trees


@numba.njit(parallel=True, cache=True, nogil=True)
def _score_candidates(feature, threshold, first, proba, roots, depth, flat, n3, off2, cand, out):  # noqa: ANN001, E501
    """:func:`_score_feature` for every 2D feature, in parallel; walks of ``depth`` steps."""
    for j in numba.prange(cand.shape[0]):
        _score_feature(j, feature, threshold, first, proba, roots, depth, flat, n3, off2, cand,
                       False, out)  # fmt: skip


@numba.njit(parallel=True, cache=True, nogil=True)
def _score_candidates_early(
    feature, threshold, first, proba, roots, depth, flat, n3, off2, cand, out
):  # noqa: ANN001, E501
    """:func:`_score_feature` for every 2D feature, in parallel; walks end at the leaves."""
    for j in numba.prange(cand.shape[0]):
        _score_feature(j, feature, threshold, first, proba, roots, depth, flat, n3, off2, cand,
                       True, out)  # fmt: skip


class CompiledForest:
    """A fitted ``RandomForestClassifier`` (binary, labels 0/1) as flat arrays; scores the
    candidate pairs (2D feature j, 3D keypoint cand[j, c]) without building the pair rows."""

    def __init__(self, forest: Any) -> None:
        classes = [int(c) for c in forest.classes_]
        if 1 not in classes:
            raise ValueError(f"forest classes {classes}: no positive class 1")
        parts = [_flatten_tree(e, classes.index(1)) for e in forest.estimators_]
        sizes = np.array([p[0].size for p in parts])
        offsets = np.r_[0, np.cumsum(sizes)[:-1]].astype(np.int32)
        self.feature = np.concatenate([p[0] for p in parts])
        self.threshold = np.concatenate([p[1] for p in parts])
        self.first = np.concatenate([p[2] + o for p, o in zip(parts, offsets, strict=True)])
        self.proba = np.concatenate([p[3] for p in parts])
        self.roots = offsets
        self.depth = np.array([e.tree_.max_depth for e in forest.estimators_], dtype=np.int32)
        self.num_features = int(forest.n_features_in_)

    @property
    def num_trees(self) -> int:
        return int(self.roots.size)

    def score_candidates(
        self,
        desc3d: np.ndarray,
        desc2d: np.ndarray,
        cand: np.ndarray,
        *,
        threads: int = 2,
        trees: slice = slice(None),
        early_exit: bool = False,
    ) -> np.ndarray:
        """(N, L) float32 forest probabilities of the pairs (desc2d[j], desc3d[cand[j, c]]),
        equal to ``predict_proba`` of the rows [desc3d[cand[j, c]], desc2d[j]]; with
        ``trees``, the mean over those trees of the forest only (a partial score).

        ``early_exit`` ends a tree's walk of a group of pairs as soon as all of them are at
        leaves: the same scores, faster where many pairs end at shallow leaves (a cascade's
        first stage, where most candidates are poor: docs/performance.md), slower where most
        walks go deep (the check costs more than the steps it saves)."""
        d3 = np.asarray(desc3d, dtype=np.float32)
        d2 = np.asarray(desc2d, dtype=np.float32)
        if d2.ndim != 2 or d2.shape[1] != 128 or d3.ndim != 2:
            raise ValueError(f"expected (K, D3) and (N, 128) descriptors: {d3.shape}, {d2.shape}")
        if d3.shape[1] + 128 != self.num_features:
            raise ValueError(f"forest takes {self.num_features} features, got {d3.shape[1]} + 128")
        cand = np.ascontiguousarray(cand, dtype=np.int64)
        if cand.ndim != 2 or cand.shape[0] != d2.shape[0]:
            raise ValueError(f"candidates {cand.shape} for {d2.shape[0]} 2D features")
        if cand.size and (cand.min() < 0 or cand.max() >= d3.shape[0]):
            raise IndexError(f"candidate indices outside 0..{d3.shape[0] - 1}")
        out = np.empty(cand.shape, dtype=np.float64)
        if cand.size == 0:
            return out.astype(np.float32)
        flat = np.concatenate([d3.ravel(), d2.ravel()])
        previous = numba.get_num_threads()
        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
        try:
            roots, depth = self.roots[trees], self.depth[trees]
            if roots.size == 0:
                raise ValueError(f"trees {trees} selects none of the {self.roots.size} trees")
            kernel = _score_candidates_early if early_exit else _score_candidates
            kernel(self.feature, self.threshold, self.first, self.proba, roots, depth, flat,
                   d3.shape[1], d3.size, cand, out)  # fmt: skip
        finally:
            numba.set_num_threads(previous)
        return out.astype(np.float32)

    def warm_up(self) -> None:
        """Compile the kernels (or load them from Numba's cache) so that no timed query pays."""
        for early_exit in (False, True):
            self.score_candidates(
                np.zeros((1, self.num_features - 128), np.float32),
                np.zeros((1, 128), np.float32),
                np.zeros((1, 1), np.int64),
                threads=1,
                early_exit=early_exit,
            )


__all__ = ["CompiledForest"]
