"""Shared by the localization benchmarks: a dataset's workflow outputs, loaded once."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from descloc.config import load_config
from descloc.datasets.base import images_in, read_cameras, read_split
from descloc.keypoints3d.features import read_features3d
from descloc.localization.localizers import LocalizeOptions, localize_options
from descloc.matching.matcher import Matcher, load_matcher

REPO = Path(__file__).resolve().parents[1]


@dataclass
class Outputs:
    """What results/{dataset} holds for localization, with the dataset's settings."""

    dataset: str
    seed: int
    params: dict[str, Any]
    results: Path  # results/{dataset}
    images: Path  # results/{dataset}/dataset/images
    queries: list[str]
    cameras: dict
    options: LocalizeOptions
    features: Any  # the 3D features (points3D, descriptors)
    matcher: Matcher


def load_outputs(dataset: str, *, threads: int) -> Outputs:
    with open(REPO / "config" / "datasets.yaml") as fh:
        cfg = load_config(yaml.safe_load(fh), base_dir=REPO)
    params = cfg.params(dataset)
    res = REPO / "results" / dataset
    split = read_split(res / "dataset" / "split.csv")
    f3d = params["features3d"]
    f = read_features3d(res / "features3d" / f"{f3d['detector']}_{f3d['descriptor']}.npz")
    return Outputs(
        dataset=dataset,
        seed=cfg.seed,
        params=params,
        results=res,
        images=res / "dataset" / "images",
        queries=images_in(split, "query"),
        cameras=read_cameras(res / "dataset" / "cameras.csv"),
        options=localize_options(params, threads=threads, seed=cfg.seed),
        features=f,
        matcher=load_matcher(res / "model" / "matcher.joblib", f.descriptors),
    )
