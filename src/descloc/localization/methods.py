"""The localization methods, one registry: what each method is called, which files and which
configuration its jobs read, how its localizer is built, and the method it refines, if any.
The workflow's rules (``workflow/rules/common.smk``), the chunk steps
(:mod:`descloc.steps.localize_chunk`, :mod:`descloc.steps.refine_chunk`), ``descloc.cli
localize``, the evaluation and the bench scripts all read it; none of them names a method.

A method either localizes the queries itself (a *localizer*: rule localize_chunk, its
``build`` gives a :class:`Localizing`) or refines the poses of another method (a *refiner*,
``refines`` set: rule refine_chunk, its ``build`` gives a :data:`Refine` function). The
shipped methods: the paper's Descriptor-Matcher, its poses refined and verified against the
map (render and match, then a guided fit to the SfM points), and the SfM baseline. Another
package adds one with an entry point of the group ``descloc.methods`` naming a
:class:`Method` (``[project.entry-points."descloc.methods"]`` in its pyproject.toml); every
installed method runs on every dataset where it is ``enabled``.

Importing this module is cheap (the workflow imports it at parse time): each ``build``
imports what it loads.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from descloc.paths import DatasetPaths

if TYPE_CHECKING:
    from descloc.localization.localizers import LocalizeOptions, Localizer
    from descloc.localization.results import QueryResult

PathLike = str | os.PathLike[str]
ENTRY_POINTS = "descloc.methods"  # the entry-point group of installed methods

# the shipped methods' names (the folders below results/{dataset}/localize/)
PAPER = "descriptor_matcher"  # the paper's method: what table.csv and the paper's tables report
REFINED = "descriptor_matcher_refined"  # the paper's poses refined against the map
BASELINE = "sfm_baseline"  # COLMAP's own localization against the SfM model

# what every chunk job reads besides its method's files (the rule's input names)
COMMON_INPUTS = ("split", "cameras", "meta", "images", "model")
# the names a chunk step's main takes besides its inputs (rules localize_chunk and
# refine_chunk pass inputs and outputs alike as keywords): no method's file may take one
STEP_KEYWORDS = ("chunk", "inliers", "query_features", "threads", "log", "located",
                 "located_features")  # fmt: skip
# the keys of the config section sparse that the localizers read: the query's SIFT is the
# sparse stage's
SIFT_KEYS = ("max_image_size", "max_num_features")


# the Descriptor-Matcher's settings where the project departs from the paper (docs/method.md,
# "Decisions"), and the paper's own value of each: which recipe made a table
RECIPE_KEYS = (
    "localize.keypoint_positions",
    "matcher.shortlist",
    "localize.covisible_photos",
    "localize.pose.final_loss_scale_px",
)
PAPER_RECIPE = {
    "localize.keypoint_positions": "cloud",
    "matcher.shortlist": "cca",
    "localize.covisible_photos": None,
    "localize.pose.final_loss_scale_px": None,
}


def recipe(params: Mapping[str, Any]) -> dict[str, Any]:
    """The values of :data:`RECIPE_KEYS` in a dataset's validated ``params``."""
    out = {}
    for key in RECIPE_KEYS:
        value: Any = params
        for part in key.split("."):
            value = value[part]
        out[key] = value
    return out


def recipe_text(values: Mapping[str, Any]) -> str:
    """One line: the recipe's settings, and whether they are the paper's."""
    items = ", ".join(f"{k} {'null' if v is None else v}" for k, v in values.items())
    if dict(values) == PAPER_RECIPE:
        return f"{items} (the paper's recipe)"
    theirs = ", ".join(f"{'null' if v is None else v}" for v in PAPER_RECIPE.values())
    return f"{items} (the paper's: {theirs}; docs/method.md)"


@dataclass(frozen=True)
class Localizing:
    """What a localizer's ``build`` gives: the localizer and the options of its queries (the
    SIFT they are extracted with, the inlier threshold)."""

    localizer: Localizer
    options: LocalizeOptions


# a refiner's ``build`` gives this: the rows of the refined method's poses table (as
# :func:`~descloc.localization.results.read_poses` reads them, with ``seconds`` and
# ``reason``), each photo's path, intrinsics and SIFT as the refined method extracted it by
# name (``image_of``, ``camera_of``, ``features_of``), to one result per row
Refine = Callable[..., "list[QueryResult]"]


@dataclass(frozen=True)
class Style:
    """How the plots draw a method: its colour and its top-view marker (shape, area)."""

    colour: str = "tab:purple"  # not the plots' grey of the train cameras
    marker: str = "o"
    size: int = 16


def _always(params: Mapping[str, Any]) -> bool:
    return True


@dataclass(frozen=True)
class Method:
    """One localization method.

    ``files(paths, params)``: the trained files its jobs read besides :data:`COMMON_INPUTS`
    (and, for a refiner, the refined method's chunk, ``located``, and its photos' SIFT,
    ``located_features``), by the rule's input name;
    ``what`` says what each is, for the messages. ``options(params)``: the configuration its
    jobs read of a dataset's validated ``params`` (a change elsewhere does not re-run them).
    ``build(files, options, threads)``: its :class:`Localizing` (a localizer) or
    :data:`Refine` (a refiner), from the job's input files by name (the common ones too) and
    its options (``options(params)`` with ``dataset``, ``method``, ``seed``)."""

    name: str
    label: str  # the tables' and plots' words
    files: Callable[[DatasetPaths, Mapping[str, Any]], dict[str, Path]]
    what: Mapping[str, str]
    options: Callable[[Mapping[str, Any]], dict[str, Any]]
    build: Callable[[Mapping[str, PathLike], Mapping[str, Any], int], Any]
    refines: str | None = None
    enabled: Callable[[Mapping[str, Any]], bool] = _always  # e.g. a switch of its section
    estimates_focal: bool = False  # a photo's focal length can be estimated with its pose
    kind: str = ""  # the paper's table 8's "type" of it
    style: Style = Style()
    disabled_hint: str = ""  # what to use instead where a dataset switches it off

    @property
    def localizes(self) -> bool:
        """Whether it localizes the queries itself (rule localize_chunk), not refines."""
        return self.refines is None


def _sift(params: Mapping[str, Any]) -> dict[str, Any]:
    return {k: params["sparse"][k] for k in SIFT_KEYS}


def _descriptor_matcher_options(params: Mapping[str, Any]) -> dict[str, Any]:
    lo = {k: v for k, v in params["localize"].items() if k not in ("chunks", "baseline")}
    return {"sparse": _sift(params), "localize": lo}


def _baseline_options(params: Mapping[str, Any]) -> dict[str, Any]:
    return {"sparse": _sift(params), "localize": {"baseline": params["localize"]["baseline"]}}


def _refined_options(params: Mapping[str, Any]) -> dict[str, Any]:
    return {"refine": params["refine"]}


def _refined_files(d: DatasetPaths, params: Mapping[str, Any]) -> dict[str, Path]:
    out = {"map": d.map, "map_report": d.map_report}
    if params["refine"]["points"] == "sfm":  # the SfM points and their train descriptors
        out["index"] = d.baseline_index
    return out


def _descriptor_matcher_files(d: DatasetPaths, params: Mapping[str, Any]) -> dict[str, Path]:
    f = params["features3d"]
    return {"matcher": d.matcher, "features": d.features3d(f["detector"], f["descriptor"])}


def _build_descriptor_matcher(
    files: Mapping[str, PathLike], options: Mapping[str, Any], threads: int
) -> Localizing:
    from descloc.features3d.features import read_features3d
    from descloc.localization import localizers as loc
    from descloc.matching.matcher import load_matcher

    opts = loc.localize_options(options, threads=threads, seed=int(options["seed"]))
    f = read_features3d(Path(files["features"]))
    matcher = load_matcher(Path(files["matcher"]), f.descriptors)
    return Localizing(
        loc.DescriptorMatcherLocalizer(matcher, f.points3D, f.descriptors, opts), opts
    )


def _build_baseline(
    files: Mapping[str, PathLike], options: Mapping[str, Any], threads: int
) -> Localizing:
    from descloc.localization import localizers as loc
    from descloc.localization.sfm_baseline import BaselineIndex

    seed = int(options["seed"])
    index = BaselineIndex.load(Path(files["index"]))
    localizer = loc.BaselineLocalizer(
        index, loc.baseline_options(options, threads=threads, seed=seed)
    )
    return Localizing(localizer, loc.baseline_localize_options(options, threads=threads, seed=seed))


def _build_refined(
    files: Mapping[str, PathLike], options: Mapping[str, Any], threads: int
) -> Refine:
    import cv2

    from descloc.localization.render_match import (
        load_render_matcher,
        refine_located,
        refine_options,
    )

    settings = refine_options(options, seed=int(options["seed"]))
    cv2.setNumThreads(max(int(threads), 1))
    matcher = load_render_matcher(
        files["map"], files["map_report"], settings, index=files.get("index")
    )
    return functools.partial(refine_located, matcher)


BUILT_IN: tuple[Method, ...] = (  # in the tables' order
    Method(
        name=PAPER,
        label="Descriptor-Matcher",
        files=_descriptor_matcher_files,
        what={"matcher": "trained matcher", "features": "3D features"},
        options=_descriptor_matcher_options,
        build=_build_descriptor_matcher,
        estimates_focal=True,
        kind="2D to 3D descriptor matching",
        style=Style("tab:red", "s", 40),
    ),
    Method(
        name=REFINED,
        label="Descriptor-Matcher, refined",
        files=_refined_files,
        what={"map": "dense map", "map_report": "map report", "index": "baseline index"},
        options=_refined_options,
        build=_build_refined,
        refines=PAPER,
        enabled=lambda params: bool(params["refine"]["enabled"]),
        estimates_focal=True,
        kind="2D to 3D descriptor matching, refined",
        style=Style("tab:green", "D", 20),
        disabled_hint=f"it has the refinement switched off (refine.enabled); use {PAPER}",
    ),
    Method(
        name=BASELINE,
        label="SfM baseline",
        files=lambda d, params: {"index": d.baseline_index},
        what={"index": "baseline index"},
        options=_baseline_options,
        build=_build_baseline,
        kind="SfM-based",
        style=Style("tab:blue", "X", 12),
    ),
)
_registered: dict[str, Method] = {}  # added in this process (register)


@functools.cache
def _installed() -> tuple[Method, ...]:
    """The methods of the installed packages' ``descloc.methods`` entry points."""
    from importlib.metadata import entry_points

    found = []
    for ep in entry_points(group=ENTRY_POINTS):
        method = ep.load()
        if not isinstance(method, Method):
            raise TypeError(f"entry point {ep.name} = {ep.value} ({ENTRY_POINTS}) is not a Method")
        found.append(method)
    return tuple(found)


def all_methods() -> tuple[Method, ...]:
    """Every method: the shipped ones in the tables' order, then the installed and the
    registered ones. Two of one name, or a refiner of an unknown method, is an error."""
    out: dict[str, Method] = {}
    for m in (*BUILT_IN, *_installed(), *_registered.values()):
        if m.name in out and out[m.name] is not m:
            raise ValueError(f"two localization methods are named {m.name!r}")
        out[m.name] = m
    for m in out.values():
        if m.refines is not None and (m.refines not in out or not out[m.refines].localizes):
            raise ValueError(f"method {m.name!r} refines {m.refines!r}, which is not a localizer")
    return tuple(out.values())


def register(method: Method) -> Method:
    """Add ``method`` in this process (a test, a notebook); a package adds one for every
    process with an entry point (the module docstring)."""
    before = _registered.get(method.name)
    _registered[method.name] = method
    try:
        all_methods()  # refuse a clash now, and keep nothing of it
    except ValueError:
        if before is None:
            del _registered[method.name]
        else:
            _registered[method.name] = before
        raise
    return method


def unregister(name: str) -> None:
    """Take a method :func:`register` added back out."""
    _registered.pop(name, None)


def names() -> list[str]:
    return [m.name for m in all_methods()]


def localizers() -> list[str]:
    """The methods rule localize_chunk runs."""
    return [m.name for m in all_methods() if m.localizes]


def refiners() -> list[str]:
    """The methods rule refine_chunk runs."""
    return [m.name for m in all_methods() if not m.localizes]


def get(name: str) -> Method:
    for m in all_methods():
        if m.name == name:
            return m
    raise ValueError(f"Unknown localization method: {name!r} (one of {', '.join(names())})")


def label(name: str) -> str:
    """A method's words, or the name itself where it is not one (a plot's other groups)."""
    return next((m.label for m in all_methods() if m.name == name), name)


def style(name: str) -> Style:
    return next((m.style for m in all_methods() if m.name == name), Style())


def chain(name: str) -> list[Method]:
    """The methods that give ``name``'s poses, in order: the localizer, then each refiner."""
    out = [get(name)]
    while out[0].refines is not None:
        out.insert(0, get(out[0].refines))
    return out


def enabled(params: Mapping[str, Any]) -> list[str]:
    """The methods a dataset runs (its tables, plots and figure show): every one ``enabled``
    by the dataset's ``params``, with the methods it refines."""
    return [m.name for m in all_methods() if all(c.enabled(params) for c in chain(m.name))]


def job_options(
    name: str, params: Mapping[str, Any], *, dataset: str, seed: int, **extra: Any
) -> dict[str, Any]:
    """What a chunk job of method ``name`` reads of the configuration: its ``options`` slice,
    with ``dataset``, ``method``, ``seed`` and ``extra`` (the chunk, the chunk count)."""
    return {"dataset": dataset, "method": name, "seed": seed, **extra, **get(name).options(params)}


def job_inputs(
    name: str, d: DatasetPaths, params: Mapping[str, Any], chunk: int | str | None = None
) -> dict[str, str]:
    """A chunk job's input files by the rule's name: :data:`COMMON_INPUTS` (the model in the
    dataset's frame, :meth:`DatasetPaths.aligned_model`), the method's ``files`` and, for a
    refiner, ``located`` and ``located_features``: chunk ``chunk`` of the method it refines
    and the photos' SIFT its localizer extracted."""
    m = get(name)
    own = m.files(d, params)
    taken = sorted(set(own) & {*COMMON_INPUTS, *STEP_KEYWORDS})
    if taken:
        raise ValueError(
            f"method {name!r} names its files {taken}, which the chunk rules use already "
            f"({', '.join((*COMMON_INPUTS, *STEP_KEYWORDS))})"
        )
    out = {
        "split": d.split,
        "cameras": d.cameras,
        "meta": d.meta,
        "images": d.images,
        "model": d.aligned_model(params["align"]["method"]),
        **own,
    }
    if m.refines is not None:
        k = "{chunk}" if chunk is None else chunk
        out["located"] = d.chunk(m.refines, k)
        out["located_features"] = d.chunk_features(m.refines, k)  # the photos' SIFT
    return {k: str(v) for k, v in out.items()}
