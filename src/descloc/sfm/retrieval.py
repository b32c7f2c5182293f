"""Image pairs for SfM matching by retrieval: each image is matched only with the images whose
SIFT looks most alike (a bag of visual words with tf-idf weights, as COLMAP's vocabulary-tree
matcher does, but with a vocabulary learnt from the dataset's own descriptors, so nothing is
downloaded), instead of with every other image (exhaustive matching, quadratic in the count).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from sklearn.cluster import MiniBatchKMeans


def _root_sift(desc: NDArray) -> NDArray[np.float32]:
    """RootSIFT (L1-normalised, square-rooted) float32 descriptors of (N, 128) SIFT."""
    d = np.asarray(desc, dtype=np.float32)
    d = d / np.maximum(d.sum(axis=1, keepdims=True), 1e-12)
    return np.sqrt(d)


def bag_of_words(
    descriptors: Sequence[NDArray], *, words: int, sample: int, seed: int
) -> NDArray[np.float64]:
    """(images, words) L2-normalised tf-idf histograms of each image's SIFT ``descriptors``
    over a vocabulary of ``words`` learnt by seeded mini-batch k-means on at most ``sample``
    of them."""
    rng = np.random.default_rng(seed)
    counts = np.array([len(d) for d in descriptors])
    if counts.sum() == 0:
        raise ValueError("retrieval: no image has SIFT descriptors")
    # the k-means sample, drawn over all descriptors without holding them all in memory
    take = np.sort(
        rng.choice(int(counts.sum()), size=min(sample, int(counts.sum())), replace=False)
    )
    starts = np.r_[0, np.cumsum(counts)]
    owner = np.searchsorted(starts, take, side="right") - 1
    fit = np.concatenate([
        _root_sift(np.asarray(descriptors[i])[take[owner == i] - starts[i]])
        for i in np.unique(owner)
    ])  # fmt: skip
    words = max(2, min(words, len(fit)))
    vocab = MiniBatchKMeans(
        n_clusters=words, random_state=seed, n_init=1, batch_size=4096, max_iter=50
    ).fit(fit)
    hist = np.zeros((len(descriptors), words))
    for i, d in enumerate(descriptors):
        if len(d):
            hist[i] = np.bincount(vocab.predict(_root_sift(d)), minlength=words)
    df = (hist > 0).sum(axis=0)
    idf = np.log(len(descriptors) / np.maximum(df, 1))
    tfidf = hist / np.maximum(hist.sum(axis=1, keepdims=True), 1) * idf
    return tfidf / np.maximum(np.linalg.norm(tfidf, axis=1, keepdims=True), 1e-12)


def retrieval_pairs(
    descriptors: Mapping[str, NDArray],
    *,
    neighbours: int,
    words: int = 1024,
    sample: int = 200_000,
    seed: int = 0,
) -> list[tuple[str, str]]:
    """Unordered image pairs (sorted names, sorted list): every image with its ``neighbours``
    most similar other images by bag-of-words cosine similarity (ties broken by name)."""
    if neighbours < 1:
        raise ValueError(f"retrieval: neighbours must be >= 1, got {neighbours}")
    names = sorted(descriptors)
    if len(names) < 2:
        return []
    bow = bag_of_words([descriptors[n] for n in names], words=words, sample=sample, seed=seed)
    sim = bow @ bow.T
    np.fill_diagonal(sim, -np.inf)
    pairs: set[tuple[str, str]] = set()
    for i in range(len(names)):
        order = np.lexsort((np.arange(len(names)), -sim[i]))  # most similar first, then by index
        for j in order[: min(neighbours, len(names) - 1)]:
            a, b = sorted((names[i], names[int(j)]))
            pairs.add((a, b))
    return sorted(pairs)


def sequential_pairs(names: Sequence[str], *, overlap: int) -> list[tuple[str, str]]:
    """Unordered image pairs (sorted names, sorted list): every image with the ``overlap``
    images that follow it in name order, the pairs of COLMAP's sequential matcher (video
    frames named in capture order: neighbours in name are neighbours in space)."""
    if overlap < 1:
        raise ValueError(f"sequential pairs: overlap must be >= 1, got {overlap}")
    ordered = sorted(names)
    return sorted((a, b) for i, a in enumerate(ordered) for b in ordered[i + 1 : i + 1 + overlap])


def write_pairs(path: Path, pairs: Sequence[tuple[str, str]]) -> Path:
    """COLMAP's image-pair list (one ``name1 name2`` line per pair)."""
    for a, b in pairs:
        if " " in a or " " in b:
            raise ValueError(f"retrieval: image names with spaces cannot be listed: {a!r}, {b!r}")
    path.write_text("".join(f"{a} {b}\n" for a, b in pairs))
    return path


__all__ = ["bag_of_words", "retrieval_pairs", "sequential_pairs", "write_pairs"]
