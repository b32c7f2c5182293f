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
from typing import Literal, get_args

Method = Literal["descriptor_matcher", "sfm_baseline"]
METHODS: tuple[Method, ...] = get_args(Method)  # the paper's method first, then the baseline
METHOD_LABELS: dict[str, str] = {
    "descriptor_matcher": "Descriptor-Matcher",
    "sfm_baseline": "SfM baseline",
}


@dataclass(frozen=True)
class DatasetPaths:
    """The files of one dataset (or of the pattern ``"{dataset}"``) below ``base``."""

    dataset: str
    base: Path = Path(".")  # the folder holding results/ and resources/

    def __post_init__(self) -> None:
        object.__setattr__(self, "base", Path(self.base))

    @property
    def results(self) -> Path:
        return self.base / "results" / self.dataset

    @property
    def resources(self) -> Path:
        return self.base / "resources" / self.dataset

    # download and extract
    def download(self, filename: str) -> Path:
        return self.resources / "downloads" / filename

    @property
    def extracted(self) -> Path:
        return self.resources / "extracted"

    # synthesize_scene and ingest
    @property
    def scene(self) -> Path:
        return self.results / "scene"

    @property
    def dataset_dir(self) -> Path:
        return self.results / "dataset"

    @property
    def split(self) -> Path:
        return self.dataset_dir / "split.csv"

    @property
    def cameras(self) -> Path:
        return self.dataset_dir / "cameras.csv"

    @property
    def gt_poses(self) -> Path:
        return self.dataset_dir / "gt_poses.csv"

    @property
    def scanner(self) -> Path:
        return self.dataset_dir / "scanner.ply"

    @property
    def images(self) -> Path:
        return self.dataset_dir / "images"

    @property
    def meta(self) -> Path:
        return self.dataset_dir / "dataset.json"

    # sparse
    @property
    def model(self) -> Path:
        return self.results / "sparse" / "model"

    @property
    def database(self) -> Path:
        return self.results / "sparse" / "database.db"

    @property
    def unregistered(self) -> Path:
        return self.results / "sparse" / "unregistered.txt"

    @property
    def alignment(self) -> Path:
        return self.results / "sparse" / "alignment.json"

    # dense_mvs and dense_map
    @property
    def fused(self) -> Path:
        return self.results / "dense" / "fused.ply"

    @property
    def fused_vis(self) -> Path:
        return self.results / "dense" / "fused.ply.vis"

    @property
    def fused_images(self) -> Path:
        return self.results / "dense" / "fused.ply.images.txt"

    @property
    def mvs_report(self) -> Path:
        return self.results / "dense" / "mvs.json"

    @property
    def workspace(self) -> Path:
        return self.results / "dense" / "workspace"

    @property
    def map(self) -> Path:
        return self.results / "dense" / "map.ply"

    @property
    def map_report(self) -> Path:
        return self.results / "dense" / "map.json"

    # features3d, train_pairs, train_matcher, baseline_index
    def features3d(self, detector: str, descriptor: str) -> Path:
        return self.results / "features3d" / f"{detector}_{descriptor}.npz"

    def features3d_report(self, detector: str, descriptor: str) -> Path:
        return self.results / "features3d" / f"{detector}_{descriptor}.json"

    @property
    def pairs(self) -> Path:
        return self.results / "train" / "pairs.npz"

    @property
    def pairs_report(self) -> Path:
        return self.results / "train" / "pairs.json"

    @property
    def matcher(self) -> Path:
        return self.results / "model" / "matcher.joblib"

    @property
    def validation(self) -> Path:
        return self.results / "model" / "validation.json"

    @property
    def baseline_index(self) -> Path:
        return self.results / "model" / "baseline_index.npz"

    # localize_chunk and localize
    def chunk(self, method: str, chunk: int | str) -> Path:
        return self.results / "localize" / method / "chunks" / f"{chunk}.csv"

    def chunk_inliers(self, method: str, chunk: int | str) -> Path:
        return self.results / "localize" / method / "chunks" / f"{chunk}.inliers.npz"

    def poses(self, method: str) -> Path:
        return self.results / "localize" / method / "poses.csv"

    def details(self, method: str) -> Path:
        return self.results / "localize" / method / "details.csv"

    # evaluate, plots, localization_figure
    @property
    def errors(self) -> Path:
        return self.results / "errors.csv"

    @property
    def table(self) -> Path:
        return self.results / "table.csv"

    @property
    def table_all(self) -> Path:
        return self.results / "table_all.csv"

    @property
    def cumulative_plot(self) -> Path:
        return self.results / "plots" / "cumulative_errors.png"

    @property
    def top_view_plot(self) -> Path:
        return self.results / "plots" / "top_view.png"

    @property
    def localization_plot(self) -> Path:
        return self.results / "plots" / "localization.png"


def paper_tables(base: str | os.PathLike[str] = ".") -> list[Path]:
    """What rule paper_tables writes: the paper's tables 1-8 beside ours, three formats."""
    out = Path(base) / "results" / "paper"
    return [out / f"table{n}.{ext}" for n in range(1, 9) for ext in ("csv", "md", "tex")]


def offline_tables(base: str | os.PathLike[str] = ".") -> list[Path]:
    """What rule offline_tables writes: the datasets available offline in one table."""
    out = Path(base) / "results" / "paper"
    return [out / f"offline.{ext}" for ext in ("csv", "md", "tex")]
