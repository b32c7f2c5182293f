"""The workflow's file layout: where each step reads and writes, under ``results/{dataset}/``
and ``resources/{dataset}/``.

The rules in ``workflow/rules/*.smk`` spell these paths out literally (so that a rule reads as
what it does); ``tests/workflow/test_layout.py`` checks that every path here is a rule's
output, written the same way. Everything else that needs the layout (the rules' helper
functions, ``bench/``, the command line) takes it from here. A path may be a pattern:
``DatasetPaths("{dataset}")`` gives the wildcard form the rules use.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path


class _File:
    """A path below a dataset's ``results/{dataset}`` (or ``resources/{dataset}``) folder."""

    def __init__(self, *parts: str, root: str = "results") -> None:
        self.parts, self.root = parts, root

    def __get__(self, obj: DatasetPaths | None, owner: type) -> Path:
        if obj is None:
            raise AttributeError("a DatasetPaths path needs an instance")
        return Path(obj.base, self.root, obj.dataset, *self.parts)


@dataclass(frozen=True)
class DatasetPaths:
    """The files of one dataset (or of the pattern ``"{dataset}"``) below ``base``."""

    dataset: str
    base: Path = Path(".")  # the folder holding results/ and resources/

    def __post_init__(self) -> None:
        object.__setattr__(self, "base", Path(self.base))

    results = _File()
    resources = _File(root="resources")
    # download and extract
    extracted = _File("extracted", root="resources")
    # synthesize_scene and ingest (the normalised layout, see descloc.data)
    scene = _File("scene")
    dataset_dir = _File("dataset")
    split = _File("dataset", "split.csv")
    cameras = _File("dataset", "cameras.csv")
    gt_poses = _File("dataset", "gt_poses.csv")
    scanner = _File("dataset", "scanner.ply")
    images = _File("dataset", "images")
    meta = _File("dataset", "dataset.json")
    # sparse
    model = _File("sparse", "model")
    database = _File("sparse", "database.db")
    unregistered = _File("sparse", "unregistered.txt")
    alignment = _File("sparse", "alignment.json")
    # align_scan (align.method scan: the sparse model and the MVS cloud in the scan's frame)
    scan_model = _File("align", "model")
    scan_fused = _File("align", "fused.ply")
    scan_alignment = _File("align", "alignment.json")
    # dense_mvs (the workspace is kept between runs) and dense_map
    fused = _File("dense", "fused.ply")
    fused_vis = _File("dense", "fused.ply.vis")
    fused_images = _File("dense", "fused.ply.images.txt")
    mvs_report = _File("dense", "mvs.json")
    workspace = _File("dense", "workspace")
    map = _File("dense", "map.ply")
    map_report = _File("dense", "map.json")
    # train_pairs, train_matcher, baseline_index
    pairs = _File("train", "pairs.npz")
    pairs_report = _File("train", "pairs.json")
    matcher = _File("model", "matcher.joblib")
    validation = _File("model", "validation.json")
    baseline_index = _File("model", "baseline_index.npz")
    # evaluate, plots, localization_figure, view3d
    errors = _File("errors.csv")
    table = _File("table.csv")
    table_all = _File("table_all.csv")
    cumulative_plot = _File("plots", "cumulative_errors.png")
    top_view_plot = _File("plots", "top_view.png")
    localization_plot = _File("plots", "localization.png")
    view_plot = _File("plots", "view.html")

    def aligned_model(self, align_method: str) -> Path:
        """The sparse model in the dataset's frame, which every step after the dense stage
        reads: rule sparse's (aligned to the ground truth where there is one), or with
        ``align.method`` scan rule align_scan's."""
        return self.scan_model if align_method == "scan" else self.model

    def download(self, filename: str) -> Path:
        return self.resources / "downloads" / filename

    def features3d(self, detector: str, descriptor: str) -> Path:
        return self.results / "features3d" / f"{detector}_{descriptor}.npz"

    def features3d_report(self, detector: str, descriptor: str) -> Path:
        return self.results / "features3d" / f"{detector}_{descriptor}.json"

    def chunk(self, method: str, chunk: int | str) -> Path:
        return self.results / "localize" / method / "chunks" / f"{chunk}.csv"

    def chunk_inliers(self, method: str, chunk: int | str) -> Path:
        return self.results / "localize" / method / "chunks" / f"{chunk}.inliers.npz"

    def chunk_features(self, method: str, chunk: int | str) -> Path:
        return self.results / "localize" / method / "chunks" / f"{chunk}.features.npz"

    def poses(self, method: str) -> Path:
        return self.results / "localize" / method / "poses.csv"

    def details(self, method: str) -> Path:
        return self.results / "localize" / method / "details.csv"


def paper_table(n: int, base: str | os.PathLike[str] = ".") -> list[Path]:
    """What rule paper_table (``n`` 1-7) or paper_table8 (``n`` 8) writes: the paper's table
    ``n`` beside ours, three formats."""
    out = Path(base) / "results" / "paper"
    return [out / f"table{n}.{ext}" for ext in ("csv", "md", "tex")]


def paper_tables(base: str | os.PathLike[str] = ".") -> list[Path]:
    """The paper's tables 1-8 beside ours, three formats each (:func:`paper_table`)."""
    return [p for n in range(1, 9) for p in paper_table(n, base)]


def offline_tables(base: str | os.PathLike[str] = ".") -> list[Path]:
    """What rule offline_tables writes: the datasets available offline in one table."""
    out = Path(base) / "results" / "paper"
    return [out / f"offline.{ext}" for ext in ("csv", "md", "tex")]
