"""The Descriptor-Matcher: a Random Forest on concatenated [3D descriptor, 2D descriptor] pairs
(paper section 3.2; docs/method.md, step 8), tuned on a validation split grouped by 3D keypoint,
with the candidate shortlist of :mod:`descloc.matching.shortlist` that keeps scoring linear;
training, saving and loading."""

from __future__ import annotations

import itertools
import logging
import platform
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from scipy import sparse

from descloc.errors import InputError
from descloc.matching.forest import CompiledForest
from descloc.matching.shortlist import (
    CCASpace,
    ObservationShortlist,
    Shortlist,
    first_unique,
    root_sift,
)
from descloc.utils.io import atomic_path

logger = logging.getLogger(__name__)

MATCHER_VERSION = 4  # 2: the shortlist's CCA space as arrays, not a CCA object; 3: the
# indices of the 3D keypoints a query is matched against (``searched``); 4: which train
# photos saw each of them (``visibility``)
RECALL_LENGTHS = (5, 10, 25, 50, 100, 200, 400, 800)
TOP1_TOLERANCE = 0.01
COST_PAIRS = 2000  # validation pairs whose decision paths measure a forest's cost


def _default_grid() -> dict[str, list[Any]]:
    return {
        "n_estimators": [32],  # 64 was never chosen (docs/method.md, grid search)
        "max_depth": [12, 24],
        "min_samples_leaf": [4],
        "max_features": ["sqrt"],
    }


@dataclass(kw_only=True)
class MatcherOptions:
    """Options of :func:`train_matcher`."""

    validation_fraction: float = 0.15  # held-out share of the 3D keypoints (grouped split)
    grid: dict[str, list[Any]] = field(default_factory=_default_grid)  # forest settings tried
    max_tuning_pairs: int = 60_000  # pairs the grid search fits on (random subset)
    max_training_pairs: int = 150_000  # pairs of the final refit (stratified subset)
    hard_negative_ratio: int = 4  # shortlist hard negatives per positive (0: none)
    top1_queries: int = 2000  # validation positives of the shortlist top-1 criterion
    # observations: the keypoints of the nearest 2D descriptors of the photos that saw them
    # (the forest trained as with cca); cca: the paper's recipe, candidates nearest in a space
    # shared by the 2D and 3D descriptors; exhaustive: the forest scores every pair
    shortlist: Literal["cca", "observations", "exhaustive"] = "observations"
    observation_length: int = 32  # observations: candidates per 2D descriptor
    shortlist_components: int = 16  # dimensions of the shared space
    shortlist_fit_pairs: int = 20_000  # positive pairs the CCA is fitted on
    shortlist_length: int | Literal["auto"] = "auto"  # candidates per 2D descriptor
    shortlist_max_length: int = 200  # auto never exceeds this (forest cost per query)
    # the 3D keypoints queries are matched against: "trained", those with a positive training
    # pair (the forest has learnt what they look like from the photos), or "all" of the map's
    search_keypoints: Literal["trained", "all"] = "trained"
    num_threads: int = 2
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0 < self.validation_fraction < 1:
            raise ValueError("matcher.validation_fraction must lie in (0, 1)")
        if self.search_keypoints not in ("trained", "all"):
            raise ValueError(f"Unknown matcher.search_keypoints: {self.search_keypoints!r}")
        if self.shortlist not in ("cca", "observations", "exhaustive"):
            raise ValueError(f"Unknown shortlist: {self.shortlist!r}")
        if self.observation_length < 1:
            raise ValueError("matcher.observation_length must be >= 1")
        if self.shortlist_length != "auto" and int(self.shortlist_length) < 1:
            raise ValueError("matcher.shortlist_length must be >= 1 or 'auto'")
        unknown = set(self.grid) - {
            "n_estimators",
            "max_depth",
            "min_samples_leaf",
            "max_features",
            "min_samples_split",
        }
        if unknown:
            raise ValueError(f"matcher.grid: unknown forest settings {sorted(unknown)}")


def pair_features(desc3d: np.ndarray, desc2d: np.ndarray) -> np.ndarray:
    """The forest's input: (M, D3 + 128) float32 [3D descriptor, 2D descriptor]."""
    return np.concatenate(
        [np.asarray(desc3d, dtype=np.float32), np.asarray(desc2d, dtype=np.float32)], axis=1
    )


@dataclass
class Matcher:
    """A trained Descriptor-Matcher: forest, shortlist, operating threshold and metadata."""

    forest: Any
    shortlist: Shortlist | ObservationShortlist
    threshold: float
    meta: dict[str, Any]
    # indices into the map's 3D keypoints that queries are matched against (the shortlist
    # holds exactly these, in this order); None: all of them
    searched: np.ndarray | None = None
    # (searched keypoints, train photos) 0/1 CSR matrix: which train photos saw each of them
    # (the training pairs' positives); None in a matcher built by hand
    visibility: sparse.csr_matrix | None = None

    def score(self, desc3d: np.ndarray, desc2d: np.ndarray) -> np.ndarray:
        """Forest probability that each (3D, 2D) pair is a match (scikit-learn, row by row)."""
        if desc3d.shape[0] == 0:
            return np.zeros(0, dtype=np.float32)
        return self.forest.predict_proba(pair_features(desc3d, desc2d))[:, 1].astype(np.float32)

    @property
    def compiled(self) -> CompiledForest:
        """The forest flattened for query-time scoring (built on first use)."""
        if getattr(self, "_compiled", None) is None:
            self._compiled = CompiledForest(self.forest)
        return self._compiled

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
        """(N, L) probabilities of the pairs (desc2d[j], desc3d[cand[j, c]]), equal to
        :meth:`score` of those pairs, without materialising them (``trees``: the mean over
        those trees only; ``early_exit``: :meth:`CompiledForest.score_candidates`)."""
        return self.compiled.score_candidates(
            desc3d, desc2d, cand, threads=threads, trees=trees, early_exit=early_exit
        )

    def warm_up(self) -> None:
        self.compiled.warm_up()


def _forest(settings: Mapping[str, Any], *, seed: int, threads: int) -> Any:
    from sklearn.ensemble import RandomForestClassifier

    return RandomForestClassifier(**settings, n_jobs=threads, random_state=seed)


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
    import sklearn
    from sklearn.model_selection import GroupShuffleSplit

    rng = np.random.default_rng(options.seed)
    label = np.asarray(pairs["label"]).astype(np.int64)
    kp = np.asarray(pairs["kp_index"]).astype(np.int64)
    d2 = np.asarray(pairs["desc2d"])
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

    # shortlist: CCA on positive train pairs, recall of the true 3D keypoint on validation
    space = None
    curve: dict[int, float] = {}
    length = desc3d.shape[0]
    pos_va = _subset(rng, va[label[va] == 1], 20_000)
    if options.shortlist in ("cca", "observations"):  # observations: trained as with cca
        pos_tr = _subset(rng, tr[label[tr] == 1], options.shortlist_fit_pairs)
        space = CCASpace.fit(
            desc3d[kp[pos_tr]], d2[pos_tr], components=options.shortlist_components
        )
        ranks = Shortlist(space, desc3d, 1).ranks(d2[pos_va], kp[pos_va])
        curve = {n: float((ranks < n).mean()) for n in RECALL_LENGTHS if n <= desc3d.shape[0]}
        length = (
            _auto_length(curve, desc3d.shape[0], options.shortlist_max_length)
            if options.shortlist_length == "auto"
            else int(options.shortlist_length)
        )
        report["shortlist"] = {
            "method": "cca",
            "components": options.shortlist_components,
            "keypoints": int(desc3d.shape[0]),
            "recall": {str(k): v for k, v in curve.items()},
            "random_recall": {str(k): k / desc3d.shape[0] for k in curve},
            "length": int(length),
            "length_rule": "auto: next step adds recall at < 2/K per candidate"
            if options.shortlist_length == "auto"
            else "configured",
        }
    else:
        report["shortlist"] = {"method": "exhaustive", "length": int(length)}
    sl = Shortlist(space, desc3d, length)

    # hard negatives (shortlist candidates) beside the random beta negatives of pairs.npz
    def with_hard(rows: np.ndarray, n_pos_rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pos_rows = rows[label[rows] == 1]
        src = _subset(rng, pos_rows, n_pos_rows)
        hk, hr = _hard_negatives(sl, src, kp, d2, points3D, beta, options.hard_negative_ratio, rng)
        k = np.concatenate([kp[rows], hk])
        r = np.concatenate([rows, hr])
        y = np.concatenate([label[rows], np.zeros(hk.size, np.int64)])
        return k, r, y

    tune = _subset(rng, tr, options.max_tuning_pairs)
    val = _subset(rng, va, max(options.max_tuning_pairs // 2, 1))
    n_hard_src = int(label[tune].sum())
    tk, trw, ty = with_hard(tune, n_hard_src)
    vk, vrw, vy = with_hard(val, int(label[val].sum()))
    x_tune, x_val = pair_features(desc3d[tk], d2[trw]), pair_features(desc3d[vk], d2[vrw])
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
            forest, sl, desc3d, d2[top1_rows], kp[top1_rows], points3D, 2 * alpha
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
    # what the forest decides at query time is the best of a feature's candidates: the best
    # shortlist top-1 wins; within TOP1_TOLERANCE of it, the cheapest forest to evaluate
    # (fewest nodes visited per pair; the grid's order breaks a tie)
    top = max(t["shortlist_top1"] for t in trials)
    best = min(
        (t for t in trials if t["shortlist_top1"] >= top - TOP1_TOLERANCE),
        key=lambda t: t["nodes_per_pair"],
    )
    report["grid"] = trials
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

    # refit on all pairs (a random subset of max_training_pairs, stratified so that the class
    # ratio, and with it the meaning of the operating threshold, stays the validated one)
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
    fk, frw, fy = with_hard(use, int(label[use].sum()))
    t0 = time.perf_counter()
    forest = _forest(best["settings"], seed=options.seed, threads=options.num_threads).fit(
        pair_features(desc3d[fk], d2[frw]), fy
    )
    report["refit"] = {
        "pairs": int(fy.size),
        "positives": int(fy.sum()),
        "hard_negatives": int(fy.size - use.size),
        "seconds": time.perf_counter() - t0,
    }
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
        np.unique(kp[label == 1])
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
    matcher = Matcher(forest, shortlist, best["threshold"], meta, searched,
                      keypoint_visibility(pairs, searched))  # fmt: skip
    return matcher, report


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
    sl = ObservationShortlist.build(
        d2, kp, options.observation_length, num_keypoints=searched.size, seed=options.seed
    )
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


def save_matcher(path: Path, matcher: Matcher) -> Path:
    """joblib dump, atomically: the forest, the shortlist's CCA space as arrays (None when
    exhaustive or observations), the observation shortlist's serialised index and labels
    (None otherwise), its length, the threshold and the metadata."""
    import joblib

    space = matcher.shortlist.space
    observations = (
        matcher.shortlist.to_dict() if isinstance(matcher.shortlist, ObservationShortlist) else None
    )
    with atomic_path(path) as tmp:
        joblib.dump(
            {
                "forest": matcher.forest,
                "shortlist": None if space is None else space.to_dict(),
                "observations": observations,
                "length": matcher.shortlist.length,
                "threshold": matcher.threshold,
                "meta": matcher.meta,
                "searched": matcher.searched,
                "visibility": None
                if matcher.visibility is None
                else {
                    "indptr": matcher.visibility.indptr,
                    "indices": matcher.visibility.indices,
                    "shape": matcher.visibility.shape,
                },  # fmt: skip
            },
            tmp,
            compress=3,
        )
    return Path(path)


def load_matcher(path: Path, desc3d: np.ndarray) -> Matcher:
    """The saved matcher, with its shortlist set up for the map's 3D descriptors; a file of
    another format version or descriptor size is an InputError naming it."""
    import joblib

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"No matcher at {path}")
    d = joblib.load(path)
    version = d.get("meta", {}).get("version") if isinstance(d, dict) else None
    if version != MATCHER_VERSION:
        raise InputError(
            f"{path}: matcher format version {version}, but this code reads "
            f"{MATCHER_VERSION} (version 4 stores which train photos saw each "
            "3D keypoint); delete the file and rerun the train_matcher step"
        )
    if desc3d.shape[1] + 128 != d["meta"]["layout"]["dims"]:
        raise InputError(
            f"{path}: trained on {d['meta']['layout']['dims'] - 128}-D 3D descriptors, "
            f"got {desc3d.shape[1]}-D"
        )
    space = None if d["shortlist"] is None else CCASpace(**d["shortlist"])
    searched = d["searched"]
    if searched is not None and (searched.size and searched.max() >= len(desc3d)):
        raise InputError(
            f"{path}: trained on a map with more 3D keypoints than the {len(desc3d)} given"
        )
    shortlist: Shortlist | ObservationShortlist
    if d.get("observations") is not None:
        shortlist = ObservationShortlist.from_dict(d["observations"])
        if searched is None or shortlist.num_keypoints != searched.size:
            raise InputError(f"{path}: its observation shortlist does not match its keypoints")
    else:
        shortlist = Shortlist(space, desc3d if searched is None else desc3d[searched], d["length"])
    visibility = None
    if d.get("visibility") is not None:
        v = d["visibility"]
        visibility = sparse.csr_matrix(
            (np.ones(v["indices"].size, dtype=np.float32), v["indices"], v["indptr"]),
            shape=tuple(v["shape"]),
        )
    return Matcher(d["forest"], shortlist, d["threshold"], d["meta"], searched, visibility)


def matcher_options(params: Mapping[str, Any], *, seed: int, threads: int) -> MatcherOptions:
    """MatcherOptions from a dataset's validated ``params`` (section matcher)."""
    return MatcherOptions(**params["matcher"], seed=seed, num_threads=threads)


__all__ = [
    "MATCHER_VERSION",
    "Matcher",
    "MatcherOptions",
    "load_matcher",
    "matcher_options",
    "pair_features",
    "save_matcher",
    "train_matcher",
]
