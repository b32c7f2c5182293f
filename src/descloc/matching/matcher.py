"""The Descriptor-Matcher: a Random Forest on concatenated [3D descriptor, 2D descriptor] pairs
(paper section 3.2; docs/method.md, step 8), tuned on a validation split grouped by 3D keypoint,
with the candidate shortlist of :mod:`descloc.matching.shortlist` that keeps scoring linear;
saving and loading (training: :mod:`descloc.matching.training`)."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from scipy import sparse

from descloc.errors import InputError
from descloc.matching.forest import CompiledForest
from descloc.matching.shortlist import CCASpace, ObservationShortlist, Shortlist
from descloc.utils.io import atomic_path

logger = logging.getLogger(__name__)

MATCHER_VERSION = 5  # 2: the shortlist's CCA space as arrays, not a CCA object; 3: the
# indices of the 3D keypoints a query is matched against (``searched``); 4: which train
# photos saw each of them (``visibility``); 5: their triangulated positions (``positions``)
# and the sparse point of each observation of the observation shortlist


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
    # (searched keypoints, 3) float64: their positions triangulated from the train photos'
    # observations (descloc.matching.positions; the cloud's point where not well
    # constrained); None: not known (pairs made without them, a matcher built by hand)
    positions: np.ndarray | None = None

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

    def score_candidates(self, *args: Any, **kwargs: Any) -> np.ndarray:
        """(N, L) probabilities of the pairs (desc2d[j], desc3d[cand[j, c]]), equal to
        :meth:`score` of those pairs, without materialising them: the compiled forest's
        :meth:`~descloc.matching.forest.CompiledForest.score_candidates`, its arguments."""
        return self.compiled.score_candidates(*args, **kwargs)

    def warm_up(self) -> None:
        self.compiled.warm_up()


def _forest(settings: Mapping[str, Any], *, seed: int, threads: int) -> Any:
    from sklearn.ensemble import RandomForestClassifier

    return RandomForestClassifier(**settings, n_jobs=threads, random_state=seed)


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
                "positions": matcher.positions,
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
            f"{MATCHER_VERSION} (version 5 stores the 3D keypoints' triangulated "
            "positions); delete the file and rerun the train_matcher step"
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
    positions = d.get("positions")
    if positions is not None and (
        positions.shape != (len(desc3d) if searched is None else searched.size, 3)
        or not np.isfinite(positions).all()
    ):
        raise InputError(f"{path}: its keypoint positions do not match its keypoints")
    return Matcher(
        d["forest"], shortlist, d["threshold"], d["meta"], searched, visibility, positions
    )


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
]
