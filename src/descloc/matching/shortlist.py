"""The Descriptor-Matcher's candidate shortlist (docs/method.md, step 8 and section 5): a
canonical-correlation space shared by the 3D and the 2D descriptors, where each 2D descriptor's
cosine nearest 3D keypoints are the forest's candidates; without a space, every keypoint. Or
(:class:`ObservationShortlist`) the keypoints of the nearest 2D descriptors of the photos that
saw them (the training pairs' positives)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import faiss
import numpy as np

from descloc.utils.ann import seeded_hnsw

CCA_MAX_ITER = 1000


def _t3(x: np.ndarray) -> np.ndarray:
    """3D descriptors for the linear shortlist: square root (Hellinger-like) of RIFT."""
    return np.sqrt(np.maximum(np.asarray(x, dtype=np.float32), 0))


def root_sift(x: np.ndarray) -> np.ndarray:
    """2D descriptors for the linear shortlist: RootSIFT of COLMAP's uint8 SIFT."""
    x = np.asarray(x, dtype=np.float32)
    return np.sqrt(x / np.maximum(x.sum(axis=1, keepdims=True), 1e-9))


def _centre_scale(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column means and standard deviations (ddof 1, a zero one set to 1) of (M, D) rows,
    computed as scikit-learn's CCA fit computes them (a float64 copy, centred in place)."""
    a = np.array(a, dtype=np.float64)
    mean = a.mean(axis=0)
    a -= mean
    std = a.std(axis=0, ddof=1)
    std[std == 0.0] = 1.0
    return mean, std


@dataclass(frozen=True, eq=False)
class CCASpace:
    """The shared space: each side's scores are (t(desc) - mean) / std @ rotations (float64),
    t the side's transform (square root of RIFT, RootSIFT); C components."""

    x_mean: np.ndarray  # (D3,) of the transformed 3D descriptors
    x_std: np.ndarray  # (D3,)
    x_rotations: np.ndarray  # (D3, C)
    y_mean: np.ndarray  # (128,) of the transformed 2D descriptors
    y_std: np.ndarray  # (128,)
    y_rotations: np.ndarray  # (128, C)

    @classmethod
    def fit(cls, desc3d: np.ndarray, desc2d: np.ndarray, *, components: int) -> CCASpace:
        """scikit-learn's CCA on matching rows (M, D3) and (M, 128); the rotations are the
        fitted model's, the centring and scaling are computed here from the same rows."""
        from sklearn.cross_decomposition import CCA

        x, y = _t3(desc3d), root_sift(desc2d)
        cca = CCA(n_components=components, max_iter=CCA_MAX_ITER).fit(x, y)
        (x_mean, x_std), (y_mean, y_std) = _centre_scale(x), _centre_scale(y)
        return cls(x_mean, x_std, cca.x_rotations_, y_mean, y_std, cca.y_rotations_)

    def scores3d(self, desc3d: np.ndarray) -> np.ndarray:
        """(K, C) float64 scores of (K, D3) 3D descriptors."""
        return (_t3(desc3d) - self.x_mean) / self.x_std @ self.x_rotations

    def scores2d(self, desc2d: np.ndarray) -> np.ndarray:
        """(N, C) float64 scores of (N, 128) 2D descriptors."""
        return (root_sift(desc2d) - self.y_mean) / self.y_std @ self.y_rotations

    def to_dict(self) -> dict[str, np.ndarray]:
        """The arrays by field name (what a saved matcher stores)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


class Shortlist:
    """Candidate 3D keypoints per 2D descriptor: cosine nearest neighbours in a CCA space
    (``space`` None: every keypoint, for the forest to score exhaustively)."""

    def __init__(self, space: CCASpace | None, keypoints: np.ndarray, length: int) -> None:
        self.space = space
        self.length = int(length)
        self.set_keypoints(keypoints)

    def set_keypoints(self, desc3d: np.ndarray) -> None:
        """Embed the map's 3D descriptors once (K, D3)."""
        self.num_keypoints = int(desc3d.shape[0])
        if self.space is None:
            self.z3 = None
            return
        z = self.space.scores3d(desc3d)
        self.z3 = np.ascontiguousarray(
            z / np.maximum(np.linalg.norm(z, axis=1, keepdims=True), 1e-12), dtype=np.float32
        )

    def embed2d(self, desc2d: np.ndarray) -> np.ndarray:
        """(N, C) float32 unit-norm embeddings of (N, 128) 2D descriptors."""
        z = self.space.scores2d(desc2d)
        return (z / np.maximum(np.linalg.norm(z, axis=1, keepdims=True), 1e-12)).astype(np.float32)

    def candidates(self, desc2d: np.ndarray, length: int | None = None) -> np.ndarray:
        """(N, L) indices of the L best 3D keypoints per 2D descriptor, best first (all K if
        exhaustive)."""
        n = desc2d.shape[0]
        if self.z3 is None:
            return np.broadcast_to(np.arange(self.num_keypoints), (n, self.num_keypoints))
        ell = min(int(length or self.length), self.num_keypoints)
        z2 = np.ascontiguousarray(self.embed2d(desc2d), dtype=np.float32)
        out = np.empty((n, ell), dtype=np.int64)
        if ell < self.num_keypoints:
            # exact top ell by cosine, in row blocks whose scores stay in cache: a selection
            # (linear time) instead of a sort of all K, then the ell sorted, best first
            step = max(1, 1_000_000 // max(self.num_keypoints, 1))
            for a in range(0, n, step):
                s = z2[a : a + step] @ self.z3.T
                top = np.argpartition(-s, ell - 1, axis=1)[:, :ell]
                top.sort(axis=1)
                order = np.argsort(-np.take_along_axis(s, top, axis=1), axis=1, kind="stable")
                out[a : a + step] = np.take_along_axis(top, order, axis=1)
            return out
        step = max(1, 4_000_000 // max(self.num_keypoints, 1))
        for a in range(0, n, step):
            out[a : a + step] = np.argsort(-(z2[a : a + step] @ self.z3.T), axis=1, kind="stable")
        return out

    def ranks(self, desc2d: np.ndarray, true_kp: np.ndarray) -> np.ndarray:
        """Rank (0 = first) of each 2D descriptor's true 3D keypoint among all keypoints."""
        z2 = self.embed2d(desc2d)
        out = np.empty(desc2d.shape[0], dtype=np.int64)
        step = max(1, 4_000_000 // max(self.num_keypoints, 1))
        for a in range(0, desc2d.shape[0], step):
            s = z2[a : a + step] @ self.z3.T
            t = s[np.arange(s.shape[0]), true_kp[a : a + step]]
            out[a : a + step] = (s > t[:, None]).sum(axis=1)
        return out


def first_unique(labels: np.ndarray, length: int) -> np.ndarray:
    """(N, length): each row's first ``length`` distinct labels in their order (labels < 0
    are no label), padded with the row's first label where it has fewer; a row with none at
    all is padded with 0 (the forest then scores keypoint 0, which selection may drop)."""
    labels = np.asarray(labels, dtype=np.int64)
    n, k = labels.shape
    order = np.argsort(labels, axis=1, kind="stable")
    sorted_ = np.take_along_axis(labels, order, axis=1)
    first = np.ones((n, k), dtype=bool)
    dup = sorted_[:, 1:] == sorted_[:, :-1]  # a repeat of the label before it (in sorted order)
    rows = np.repeat(np.arange(n), k - 1).reshape(n, k - 1)
    first[rows[dup], order[:, 1:][dup]] = False
    first &= labels >= 0
    count = np.cumsum(first, axis=1)
    take = first & (count <= length)
    fill = np.where(first.any(axis=1), labels[np.arange(n), np.argmax(first, axis=1)], 0)
    out = np.repeat(fill[:, None], length, axis=1)
    r, c = np.nonzero(take)
    out[r, count[r, c] - 1] = labels[r, c]
    return out


class ObservationShortlist:
    """Candidate 3D keypoints per 2D descriptor from the photos that saw them: the nearest
    (RootSIFT, L2) of the 2D descriptors of the training pairs' positives, each labelled with
    its 3D keypoint, give each query descriptor the keypoints of its nearest observations,
    nearest first. A faiss HNSW index (built on one thread with a seed: the same inputs give
    the same index); the forest then decides among these candidates as among the CCA ones."""

    def __init__(self, index: Any, labels: np.ndarray, length: int, *, num_keypoints: int,
                 neighbours_per_candidate: int = 4,
                 points: np.ndarray | None = None) -> None:  # fmt: skip
        self.index = index
        self.labels = np.asarray(labels, dtype=np.int64)
        self.length = int(length)
        self.num_keypoints = int(num_keypoints)
        self.neighbours_per_candidate = int(neighbours_per_candidate)
        # (M, 3) float64: the sparse point each observation is of (None: not known)
        self.points = None if points is None else np.asarray(points, dtype=np.float64)
        if self.points is not None and self.points.shape != (self.labels.size, 3):
            raise ValueError(f"observation points {self.points.shape}, labels {self.labels.size}")
        self.space = None  # no CCA space (what save_matcher reads of a CCA shortlist)

    @classmethod
    def build(cls, desc2d: np.ndarray, labels: np.ndarray, length: int, *, num_keypoints: int,
              seed: int, hnsw_m: int = 16, ef_construction: int = 64, ef_search: int = 64,
              points: np.ndarray | None = None) -> ObservationShortlist:  # fmt: skip
        """The index over ``desc2d`` (M, 128) uint8 SIFT labelled ``labels`` (M,) keypoints
        (``points``: the sparse point of each, (M, 3))."""
        index = seeded_hnsw(root_sift(desc2d), m=hnsw_m, ef_construction=ef_construction, seed=seed)
        index.hnsw.efSearch = ef_search
        return cls(index, labels, length, num_keypoints=num_keypoints, points=points)

    def search(
        self, desc2d: np.ndarray, length: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`candidates` and the nearest observations they came from: (N, L) keypoint
        indices and (N, k) observation indices, nearest first (-1: none)."""
        ell = min(int(length or self.length), self.length, self.num_keypoints)
        k = max(ell * self.neighbours_per_candidate, ell)
        _, nn = self.index.search(np.ascontiguousarray(root_sift(desc2d), dtype=np.float32), k)
        return first_unique(self._labels(nn), ell), nn

    def _labels(self, nn: np.ndarray) -> np.ndarray:
        """The keypoint of each observation index of ``nn`` (-1 where none was found)."""
        return np.where(nn >= 0, self.labels[np.maximum(nn, 0)], -1)

    def candidates(self, desc2d: np.ndarray, length: int | None = None) -> np.ndarray:
        """(N, L) 3D keypoint indices per 2D descriptor, the keypoints of its nearest
        observations, nearest first; L is at most this shortlist's own length (more
        candidates than the observations separate add only pairs for the forest)."""
        return self.search(desc2d, length)[0]

    def nearest_points(self, nn: np.ndarray, keypoints: np.ndarray) -> np.ndarray:
        """(N, 3): for row j of ``nn`` (:meth:`search`'s observations of one 2D descriptor)
        the sparse point of its nearest observation of keypoint ``keypoints[j]``; NaN where
        none of the row's observations is of it."""
        if self.points is None:
            raise ValueError("this observation shortlist has no points (pairs made without them)")
        of = self._labels(nn) == np.asarray(keypoints)[:, None]
        hit = of.any(axis=1)
        out = np.full((nn.shape[0], 3), np.nan)
        out[hit] = self.points[nn[hit, np.argmax(of[hit], axis=1)]]
        return out

    def to_dict(self) -> dict[str, Any]:
        """What a saved matcher stores: the serialised index, the labels and points."""
        return {"index": np.asarray(faiss.serialize_index(self.index), dtype=np.uint8),
                "labels": self.labels, "length": self.length,
                "num_keypoints": self.num_keypoints,
                "neighbours_per_candidate": self.neighbours_per_candidate,
                "points": self.points}  # fmt: skip

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ObservationShortlist:
        index = faiss.deserialize_index(np.ascontiguousarray(d["index"]))
        return cls(index, d["labels"], d["length"], num_keypoints=d["num_keypoints"],
                   neighbours_per_candidate=d["neighbours_per_candidate"],
                   points=d.get("points"))  # fmt: skip


__all__ = ["CCASpace", "ObservationShortlist", "Shortlist", "first_unique", "root_sift"]
