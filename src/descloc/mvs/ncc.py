"""Photo-consistency: the windowed NCC of a reference image with warped source images
(``cv2.boxFilter`` sums over (2 radius + 1)^2 windows), aggregated over the sources as the
mean of the best ``top_k`` (robust to occlusion)."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

F32 = NDArray[np.float32]


class RefStats:
    """Reference image and its windowed statistics for NCC."""

    def __init__(self, image: F32, radius: int, min_std: float) -> None:
        self.image = image
        self.ksize = (2 * radius + 1, 2 * radius + 1)
        mean = self.box(image)
        var = self.box(image * image) - mean * mean
        self.mean = mean
        self.textured = var >= np.float32(min_std**2)
        self.inv_std = (1.0 / np.sqrt(np.maximum(var, np.float32(1e-8)))).astype(np.float32)

    def box(self, a: F32) -> F32:
        return cv2.boxFilter(a, -1, self.ksize, borderType=cv2.BORDER_REFLECT)

    def normalized(self, image: F32) -> F32:
        """(image - local mean) / local std over this window size."""
        mean = self.box(image)
        var = self.box(image * image) - mean * mean
        return ((image - mean) / np.sqrt(np.maximum(var, np.float32(1e-6)))).astype(np.float32)

    def ncc(self, warped: F32) -> F32:
        """Windowed NCC of the reference with a warped source image."""
        m_s = self.box(warped)
        m_ss = self.box(warped * warped)
        m_rs = self.box(self.image * warped)
        var_s = m_ss - m_s * m_s
        np.maximum(var_s, np.float32(1e-6), out=var_s)
        cov = m_rs - self.mean * m_s
        cov *= self.inv_std
        cov /= np.sqrt(var_s)
        return cov


class TopK:
    """Running mean of the k largest values over a sequence of arrays (sorted insertion)."""

    def __init__(self, shape: tuple[int, ...], k: int) -> None:
        self.slots = [np.full(shape, -1.0, np.float32) for _ in range(k)]

    def add(self, value: F32) -> None:
        v = value
        for i, slot in enumerate(self.slots):
            hi = np.maximum(slot, v)
            if i + 1 < len(self.slots):
                v = np.minimum(slot, v)
            self.slots[i] = hi

    def mean(self) -> F32:
        out = self.slots[0].copy()
        for s in self.slots[1:]:
            out += s
        out *= np.float32(1.0 / len(self.slots))
        return out


def top_k(top_k: int, num_sources: int) -> int:
    """Views averaged: top_k, but at most half of the sources (rounded up)."""
    return max(1, min(top_k, (num_sources + 1) // 2))
