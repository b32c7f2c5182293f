"""Training the Descriptor-Matcher (:func:`train_matcher`): the shortlist (CCA) and its recall
curve, hard negatives from it, the grid search on a validation split grouped by 3D keypoint,
the validation metrics and the refit on all pairs (paper section 3.2; docs/method.md, step 8).
"""

from __future__ import annotations

import itertools
import logging
import platform
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy import sparse

from descloc.matching.matcher import (
    MATCHER_VERSION,
    Matcher,
    MatcherOptions,
    _forest,
    pair_features,
)
from descloc.matching.shortlist import (
    CCASpace,
    ObservationShortlist,
    Shortlist,
    first_unique,
    root_sift,
)

logger = logging.getLogger(__name__)

RECALL_LENGTHS = (5, 10, 25, 50, 100, 200, 400, 800)
TOP1_TOLERANCE = 0.01
COST_PAIRS = 2000  # validation pairs whose decision paths measure a forest's cost


def _metrics(y: np.ndarray, p: np.ndarray, threshold: float | None = None) -> dict[str, float]:
    from sklearn.metrics import average_precision_score, roc_auc_score

    out = {
        "roc_auc": float(roc_auc_score(y, p)),
        "average_precision": float(average_precision_score(y, p)),
    }
    if threshold is None:  # the F1-optimal threshold
        grid = np.unique(np.round(p, 3))
        best = (-1.0, 0.5)
        for t in grid:
            sel = p >= t
            tp = float((sel & (y == 1)).sum())
            if sel.sum() == 0 or tp == 0:
                continue
            prec, rec = tp / sel.sum(), tp / (y == 1).sum()
            f1 = 2 * prec * rec / (prec + rec)
            if f1 > best[0]:
                best = (f1, float(t))
        threshold = best[1]
    sel = p >= threshold
    tp = float((sel & (y == 1)).sum())
    out["threshold"] = float(threshold)
    out["precision"] = tp / max(float(sel.sum()), 1.0)
    out["recall"] = tp / max(float((y == 1).sum()), 1.0)
    return out


def _subset(rng: np.random.Generator, idx: np.ndarray, n: int) -> np.ndarray:
    return np.sort(rng.choice(idx, n, replace=False)) if idx.size > n else idx


def _auto_length(curve: dict[int, float], num_keypoints: int, cap: int) -> int:
    """Shortest list beyond which a further candidate is hardly better than a random one:
    the first length whose next step adds recall at under twice the random rate 1/K."""
    lengths = sorted(curve)
    for a, b in itertools.pairwise(lengths):
        if b > cap:
            return min(a, cap)
        if (curve[b] - curve[a]) / (b - a) < 2.0 / max(num_keypoints, 1):
            return a
    return min(lengths[-1], cap)


def _hard_negatives(
    sl: Shortlist,
    rows: np.ndarray,
    kp: np.ndarray,
    d2: np.ndarray,
    points3D: np.ndarray | None,
    beta: float,
    per_positive: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Negatives the forest meets at query time: shortlist candidates of a positive's 2D
    descriptor whose 3D keypoint lies farther than beta from the true one. Returns (3D keypoint
    index, row of the 2D descriptor) pairs."""
    if per_positive <= 0 or rows.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    cand = sl.candidates(d2[rows])
    pick = rng.integers(0, cand.shape[1], size=(rows.size, per_positive))
    neg = np.take_along_axis(cand, pick, axis=1)
    true = kp[rows][:, None]
    if points3D is not None:
        far = np.linalg.norm(points3D[neg] - points3D[true], axis=2) > beta
    else:
        far = neg != true
    r = np.broadcast_to(rows[:, None], neg.shape)
    return neg[far], r[far]


def _top1_in_shortlist(
    forest: Any,
    sl: Shortlist,
    desc3d: np.ndarray,
    d2: np.ndarray,
    true_kp: np.ndarray,
    points3D: np.ndarray | None,
    radius: float,
) -> tuple[float, int]:
    """Among validation positives with a correct candidate in their shortlist, the share for
    which the forest's best candidate is correct: the decision it makes per query feature.
    Correct: the true 3D keypoint, or one within ``radius`` of it (keypoints found at
    neighbouring scales sit a voxel apart and serve the pose equally)."""
    cand = sl.candidates(d2)
    if points3D is not None and radius > 0:
        ok = np.linalg.norm(points3D[cand] - points3D[true_kp][:, None], axis=2) <= radius
    else:
        ok = cand == true_kp[:, None]
    hit = ok.any(axis=1)
    if not hit.any():
        return 0.0, 0
    c, q, okh = cand[hit], d2[hit], ok[hit]
    n, ell = c.shape
    p = forest.predict_proba(pair_features(desc3d[c.reshape(-1)], np.repeat(q, ell, axis=0)))
    best = np.argmax(p[:, 1].reshape(n, ell), axis=1)
    return float(np.mean(okh[np.arange(n), best])), int(n)


@dataclass
class _Training:
    """The training pairs as :func:`train_matcher`'s phases share them: each pair's label,
    3D keypoint and 2D descriptor, the map's descriptors (and positions, with α and β), the
    options and the one generator every random draw comes from, in a fixed order."""

    desc3d: np.ndarray
    label: np.ndarray
    kp: np.ndarray
    d2: np.ndarray
    points3D: np.ndarray | None
    alpha: float
    beta: float
    options: MatcherOptions
    rng: np.random.Generator

    def with_hard(
        self, sl: Shortlist, rows: np.ndarray, n_pos_rows: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pairs ``rows`` and hard negatives (shortlist candidates) of up to
        ``n_pos_rows`` of their positives, beside the random β negatives of pairs.npz: 3D
        keypoint, row of the 2D descriptor and label of each."""
        label, kp = self.label, self.kp
        src = _subset(self.rng, rows[label[rows] == 1], n_pos_rows)
        hk, hr = _hard_negatives(sl, src, kp, self.d2, self.points3D, self.beta,
                                 self.options.hard_negative_ratio, self.rng)  # fmt: skip
        k = np.concatenate([kp[rows], hk])
        r = np.concatenate([rows, hr])
        y = np.concatenate([label[rows], np.zeros(hk.size, np.int64)])
        return k, r, y

    def features(self, k: np.ndarray, r: np.ndarray) -> np.ndarray:
        return pair_features(self.desc3d[k], self.d2[r])


def train_matcher(
    *,
    desc3d: np.ndarray,
    pairs: Mapping[str, np.ndarray],
    options: MatcherOptions,
    points3D: np.ndarray | None = None,
    alpha: float = 0.0,
    beta: float = 0.0,
) -> tuple[Matcher, dict[str, Any]]:
    """Shortlist (CCA) and its recall curve, hard negatives from it, grid search on a grouped
    validation split, validation metrics, then the refit on all pairs.

    ``points3D`` (K, 3), ``alpha`` and ``beta`` (the pairs' α and β, map units) let hard
    negatives respect β and count a candidate within 2α of the true keypoint as correct."""
    from sklearn.model_selection import GroupShuffleSplit

    t = _Training(
        desc3d=desc3d,
        label=np.asarray(pairs["label"]).astype(np.int64),
        kp=np.asarray(pairs["kp_index"]).astype(np.int64),
        d2=np.asarray(pairs["desc2d"]),
        points3D=points3D,
        alpha=alpha,
        beta=beta,
        options=options,
        rng=np.random.default_rng(options.seed),
    )
    label, kp = t.label, t.kp
    if label.sum() == 0 or (label == 0).sum() == 0:
        raise ValueError("matcher: the training pairs need both positives and negatives")
    split = GroupShuffleSplit(
        n_splits=1, test_size=options.validation_fraction, random_state=options.seed
    )
    tr, va = next(split.split(kp, label, groups=kp))
    report: dict[str, Any] = {
        "pairs": int(label.size),
        "positives": int(label.sum()),
        "train_pairs": int(tr.size),
        "validation_pairs": int(va.size),
        "validation_keypoints": int(np.unique(kp[va]).size),
        "grouped_by": "3D keypoint",
    }
    pos_va = _subset(t.rng, va[label[va] == 1], 20_000)
    space, length, report["shortlist"] = _fit_shortlist(t, tr, pos_va)
    sl = Shortlist(space, desc3d, length)
    best, report["grid"] = _grid_search(t, sl, tr, va, pos_va)
    report["chosen"] = best["settings"]
    report["validation"] = {
        k: best[k]
        for k in (
            "roc_auc",
            "average_precision",
            "threshold",
            "precision",
            "recall",
            "shortlist_top1",
            "shortlist_top1_queries",
        )
    }
    report["validation"]["negatives"] = "random beyond beta (pairs.npz) + shortlist hard negatives"
    forest, report["refit"] = _refit(t, sl, best["settings"])
    return _assemble(t, pairs, forest, best, space, length, report)


def _fit_shortlist(
    t: _Training, tr: np.ndarray, pos_va: np.ndarray
) -> tuple[CCASpace | None, int, dict[str, Any]]:
    """The shortlist's CCA space (fitted on positive train pairs; None: exhaustive), its
    length, and its report with the recall of the true 3D keypoint on the validation
    positives ``pos_va`` (observations: trained as with cca)."""
    options, desc3d, label = t.options, t.desc3d, t.label
    if options.shortlist not in ("cca", "observations"):
        return None, desc3d.shape[0], {"method": "exhaustive", "length": int(desc3d.shape[0])}
    pos_tr = _subset(t.rng, tr[label[tr] == 1], options.shortlist_fit_pairs)
    space = CCASpace.fit(
        desc3d[t.kp[pos_tr]], t.d2[pos_tr], components=options.shortlist_components
    )
    ranks = Shortlist(space, desc3d, 1).ranks(t.d2[pos_va], t.kp[pos_va])
    curve = {n: float((ranks < n).mean()) for n in RECALL_LENGTHS if n <= desc3d.shape[0]}
    auto = options.shortlist_length == "auto"
    length = (
        _auto_length(curve, desc3d.shape[0], options.shortlist_max_length)
        if auto
        else int(options.shortlist_length)
    )
    return (
        space,
        length,
        {
            "method": "cca",
            "components": options.shortlist_components,
            "keypoints": int(desc3d.shape[0]),
            "recall": {str(k): v for k, v in curve.items()},
            "random_recall": {str(k): k / desc3d.shape[0] for k in curve},
            "length": int(length),
            "length_rule": (
                "auto: next step adds recall at < 2/K per candidate" if auto else "configured"
            ),
        },
    )


def _grid_search(
    t: _Training, sl: Shortlist, tr: np.ndarray, va: np.ndarray, pos_va: np.ndarray
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Each forest setting of the grid fitted on a subset of the train pairs (with hard
    negatives) and scored on the validation pairs; the chosen trial and all of them. What the
    forest decides at query time is the best of a feature's candidates: the best shortlist
    top-1 wins; within TOP1_TOLERANCE of it, the cheapest forest to evaluate (fewest nodes
    visited per pair; the grid's order breaks a tie)."""
    options, label, rng = t.options, t.label, t.rng
    tune = _subset(rng, tr, options.max_tuning_pairs)
    val = _subset(rng, va, max(options.max_tuning_pairs // 2, 1))
    tk, trw, ty = t.with_hard(sl, tune, int(label[tune].sum()))
    vk, vrw, vy = t.with_hard(sl, val, int(label[val].sum()))
    x_tune, x_val = t.features(tk, trw), t.features(vk, vrw)
    top1_rows = _subset(rng, pos_va, options.top1_queries)
    keys = sorted(options.grid)
    trials = []
    for values in itertools.product(*(options.grid[k] for k in keys)):
        settings = dict(zip(keys, values, strict=True))
        t0 = time.perf_counter()
        forest = _forest(settings, seed=options.seed, threads=options.num_threads).fit(x_tune, ty)
        t1 = time.perf_counter()
        p = forest.predict_proba(x_val)[:, 1]
        t2 = time.perf_counter()
        # the cost that chooses: nodes visited per pair (what query-time scoring walks),
        # counted, not timed, so that the choice, and the table, do not depend on the load
        nodes = float(forest.decision_path(x_val[:COST_PAIRS])[0].sum()) / min(
            len(x_val), COST_PAIRS
        )
        m = _metrics(vy, p)
        top1, n_top1 = _top1_in_shortlist(
            forest, sl, t.desc3d, t.d2[top1_rows], t.kp[top1_rows], t.points3D, 2 * t.alpha
        )
        trials.append(
            {
                "settings": settings,
                **m,
                "shortlist_top1": top1,
                "shortlist_top1_queries": n_top1,
                "fit_seconds": t1 - t0,
                "nodes_per_pair": nodes,
                "us_per_pair": 1e6 * (t2 - t1) / max(len(vy), 1),
            }
        )
        logger.info(
            "matcher grid %s: AUC %.4f AP %.4f top-1 in shortlist %.3f (%.1f us/pair)",
            settings,
            m["roc_auc"],
            m["average_precision"],
            top1,
            trials[-1]["us_per_pair"],
        )
    top = max(trial["shortlist_top1"] for trial in trials)
    best = min(
        (trial for trial in trials if trial["shortlist_top1"] >= top - TOP1_TOLERANCE),
        key=lambda trial: trial["nodes_per_pair"],
    )
    return best, trials


def _refit(t: _Training, sl: Shortlist, settings: Mapping[str, Any]) -> tuple[Any, dict[str, Any]]:
    """The chosen forest refitted on all pairs (a random subset of max_training_pairs,
    stratified so that the class ratio, and with it the meaning of the operating threshold,
    stays the validated one) with their hard negatives, and its report."""
    options, label, rng = t.options, t.label, t.rng
    keep = min(1.0, options.max_training_pairs / label.size)
    pos_all, neg_all = np.flatnonzero(label == 1), np.flatnonzero(label == 0)
    use = np.sort(
        np.concatenate(
            [
                _subset(rng, pos_all, int(round(keep * pos_all.size))),
                _subset(rng, neg_all, int(round(keep * neg_all.size))),
            ]
        )
    )
    fk, frw, fy = t.with_hard(sl, use, int(label[use].sum()))
    t0 = time.perf_counter()
    forest = _forest(settings, seed=options.seed, threads=options.num_threads).fit(
        t.features(fk, frw), fy
    )
    return forest, {
        "pairs": int(fy.size),
        "positives": int(fy.sum()),
        "hard_negatives": int(fy.size - use.size),
        "seconds": time.perf_counter() - t0,
    }


def _assemble(
    t: _Training,
    pairs: Mapping[str, np.ndarray],
    forest: Any,
    best: Mapping[str, Any],
    space: CCASpace | None,
    length: int,
    report: dict[str, Any],
) -> tuple[Matcher, dict[str, Any]]:
    """The matcher: the refitted ``forest`` at the ``best`` trial's threshold, the 3D
    keypoints it searches (options.search_keypoints) with their shortlist and visibility,
    and its metadata; ``report`` completed."""
    import sklearn

    desc3d, options = t.desc3d, t.options
    meta = {
        "version": MATCHER_VERSION,
        "layout": {
            "input": f"[3D descriptor ({desc3d.shape[1]} float32), 2D SIFT (128 uint8 as float32)]",
            "dims": int(desc3d.shape[1] + 128),
        },
        "settings": best["settings"],
        "threshold": best["threshold"],
        "options": asdict(options),
        "versions": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "scikit-learn": sklearn.__version__,
        },
    }
    searched = (
        np.unique(t.kp[t.label == 1])
        if options.search_keypoints == "trained"
        else np.arange(len(desc3d), dtype=np.int64)
    )
    meta["searched_keypoints"] = {"rule": options.search_keypoints, "count": int(searched.size),
                                  "of": int(len(desc3d))}  # fmt: skip
    report["searched_keypoints"] = meta["searched_keypoints"]
    shortlist: Shortlist | ObservationShortlist = Shortlist(space, desc3d[searched], length)
    if options.shortlist == "observations":
        shortlist, report["shortlist"]["observations"] = _observation_shortlist(
            pairs, searched, options
        )
    positions = _positions(pairs, searched)
    matcher = Matcher(forest, shortlist, best["threshold"], meta, searched,
                      keypoint_visibility(pairs, searched), positions)  # fmt: skip
    return matcher, report


def _positions(pairs: Mapping[str, np.ndarray], searched: np.ndarray) -> np.ndarray | None:
    """The searched keypoints' positions triangulated from their observations (float64,
    pairs.npz ``keypoint_xyz``; the cloud's point where not well constrained); None for pairs
    made without them (a matcher then localizes with the cloud's points only)."""
    if "keypoint_xyz" not in pairs:
        return None
    xyz = np.asarray(pairs["keypoint_xyz"], dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] != 3 or (searched.size and searched.max() >= len(xyz)):
        raise ValueError(f"pairs: keypoint_xyz has shape {xyz.shape}, not (keypoints, 3)")
    if not np.isfinite(xyz[searched]).all():
        raise ValueError("pairs: keypoint_xyz holds non-finite positions")
    return xyz[searched]


def keypoint_visibility(pairs: Mapping[str, np.ndarray], searched: np.ndarray) -> sparse.csr_matrix:
    """(len(searched), train photos) 0/1 CSR matrix: row i marks the train photos in which a
    positive of keypoint ``searched[i]`` lies (ζ-matching: the photos that saw it)."""
    label = np.asarray(pairs["label"]).astype(bool)
    kp = np.asarray(pairs["kp_index"])[label].astype(np.int64)
    image = np.asarray(pairs["image_index"])[label].astype(np.int64)
    photos = len(pairs["image_names"])
    where = np.full(int(max(kp.max(initial=-1), searched.max(initial=-1))) + 1, -1, np.int64)
    where[searched] = np.arange(searched.size)
    ok = where[kp] >= 0
    m = sparse.csr_matrix(
        (np.ones(int(ok.sum()), dtype=np.float32), (where[kp[ok]], image[ok])),
        shape=(searched.size, photos),
    )
    m.sum_duplicates()
    m.data[:] = 1.0
    return m


OBSERVATION_RECALL_LENGTHS = (1, 2, 4, 8, 16, 32, 64)


def _observation_shortlist(
    pairs: Mapping[str, np.ndarray], searched: np.ndarray, options: MatcherOptions
) -> tuple[ObservationShortlist, dict[str, Any]]:
    """The shortlist of the positives' 2D descriptors (labelled by position in ``searched``)
    and its recall: for up to 2,000 positives, whether their keypoint is among the first L
    found from the other photos' observations (the positive's own photo left out, as a new
    photo has none), at each L of OBSERVATION_RECALL_LENGTHS."""
    label = np.asarray(pairs["label"]).astype(bool)
    kp = np.asarray(pairs["kp_index"])[label]
    image = np.asarray(pairs["image_index"])[label]
    d2 = np.asarray(pairs["desc2d"])[label]
    where = np.full(int(max(kp.max(), searched.max())) + 1, -1, dtype=np.int64)
    where[searched] = np.arange(searched.size)
    ok = where[kp] >= 0
    kp, image, d2 = where[kp[ok]], image[ok], d2[ok]
    # each observation's sparse point (float64, the dataset's frame): where a query feature
    # matched to the keypoint is, when its nearest observation of the keypoint is this one
    points = (
        np.asarray(pairs["point3D_xyz"], dtype=np.float64)[label][ok]
        if "point3D_xyz" in pairs
        else None
    )
    if points is not None and not np.isfinite(points).all():
        raise ValueError("pairs: point3D_xyz holds non-finite positions")
    sl = ObservationShortlist.build(
        d2, kp, options.observation_length, num_keypoints=searched.size, seed=options.seed,
        points=points,
    )  # fmt: skip
    rng = np.random.default_rng([options.seed, 31])
    probe = _subset(rng, np.arange(kp.size), 2000)
    longest = max(OBSERVATION_RECALL_LENGTHS)
    k = 4 * longest + 32  # room for the probe's own photo's observations, which are dropped
    _, nn = sl.index.search(np.ascontiguousarray(root_sift(d2[probe]), dtype=np.float32), k)
    labels = np.where(nn >= 0, kp[np.maximum(nn, 0)], -1)
    labels[(nn >= 0) & (image[np.maximum(nn, 0)] == image[probe][:, None])] = -1
    ranked = first_unique(labels, longest)
    hit = ranked == kp[probe][:, None]
    recall = {str(n): float(hit[:, :n].any(axis=1).mean()) for n in OBSERVATION_RECALL_LENGTHS}
    report = {"observations": int(kp.size), "length": options.observation_length,
              "recall_other_photos": recall, "probes": int(probe.size)}  # fmt: skip
    logger.info("matcher: observation shortlist over %d observations of %d keypoints, recall "
                "%s", kp.size, searched.size, recall)  # fmt: skip
    return sl, report


__all__ = ["keypoint_visibility", "train_matcher"]
