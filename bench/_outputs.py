"""Shared by the localization benchmarks: a dataset's workflow outputs, loaded once."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from descloc.config import load_config, load_config_files
from descloc.data import images_in, read_cameras, read_meta, read_split, units_of
from descloc.features3d.features import read_features3d
from descloc.localization.localizers import LocalizeOptions, localize_options
from descloc.matching.matcher import Matcher, load_matcher
from descloc.paths import DatasetPaths

REPO = Path(__file__).resolve().parents[1]


@dataclass
class Outputs:
    """What results/{dataset} holds for localization, with the dataset's settings."""

    dataset: str
    seed: int
    params: dict[str, Any]
    paths: DatasetPaths  # its files
    unit: str  # its position unit (dataset.json): "m" or "model units"
    images: Path  # results/{dataset}/dataset/images
    queries: list[str]
    cameras: dict
    options: LocalizeOptions
    features: Any  # the 3D features (points3D, descriptors)

    @functools.cached_property
    def matcher(self) -> Matcher:
        """The trained matcher, loaded where a benchmark asks for it (bench_localize takes
        the one its registry-built localizer loaded)."""
        return load_matcher(self.paths.matcher, self.features.descriptors)


def load_outputs(
    dataset: str, *, threads: int, base: Path = REPO, configfiles: list[Path] | None = None
) -> Outputs:
    """``base/results/{dataset}``'s outputs (``base``: a checkout or a workflow's directory),
    with config/datasets.yaml and ``configfiles`` over it (as ``snakemake --configfile``)."""
    if configfiles:
        cfg = load_config_files([REPO / "config" / "datasets.yaml", *configfiles], base_dir=REPO)
    else:
        with open(REPO / "config" / "datasets.yaml") as fh:
            cfg = load_config(yaml.safe_load(fh), base_dir=REPO)
    params = cfg.params(dataset)
    d = DatasetPaths(dataset, base=base)
    split = read_split(d.split)
    f3d = params["features3d"]
    f = read_features3d(d.features3d(f3d["detector"], f3d["descriptor"]))
    return Outputs(
        dataset=dataset,
        seed=cfg.seed,
        params=params,
        paths=d,
        unit=units_of(read_meta(d.meta)),
        images=d.images,
        queries=images_in(split, "query"),
        cameras=read_cameras(d.cameras),
        options=localize_options(params, threads=threads, seed=cfg.seed),
        features=f,
    )
