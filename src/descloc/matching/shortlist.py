"""The Descriptor-Matcher's candidate shortlist (docs/method.md, step 8 and section 5): a
canonical-correlation space shared by the 3D and the 2D descriptors, where each 2D descriptor's
cosine nearest 3D keypoints are the forest's candidates; without a space, every keypoint."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

CCA_MAX_ITER = 1000


def _t3(x: np.ndarray) -> np.ndarray:
    """3D descriptors for the linear shortlist: square root (Hellinger-like) of RIFT."""
    return np.sqrt(np.maximum(np.asarray(x, dtype=np.float32), 0))


def _t2(x: np.ndarray) -> np.ndarray:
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

        x, y = _t3(desc3d), _t2(desc2d)
        cca = CCA(n_components=components, max_iter=CCA_MAX_ITER).fit(x, y)
        (x_mean, x_std), (y_mean, y_std) = _centre_scale(x), _centre_scale(y)
        return cls(x_mean, x_std, cca.x_rotations_, y_mean, y_std, cca.y_rotations_)

    def scores3d(self, desc3d: np.ndarray) -> np.ndarray:
        """(K, C) float64 scores of (K, D3) 3D descriptors."""
        return (_t3(desc3d) - self.x_mean) / self.x_std @ self.x_rotations

    def scores2d(self, desc2d: np.ndarray) -> np.ndarray:
        """(N, C) float64 scores of (N, 128) 2D descriptors."""
        return (_t2(desc2d) - self.y_mean) / self.y_std @ self.y_rotations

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


__all__ = ["CCASpace", "Shortlist"]
