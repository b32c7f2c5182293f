"""``python -m descloc.cli summary``: which datasets a snakemake command line builds."""

from __future__ import annotations

from pathlib import Path

import yaml

from descloc.cli import datasets_of_targets
from descloc.config import load_config

REPO = Path(__file__).resolve().parents[1]


def _cfg(**top: object):
    with open(REPO / "config" / "datasets.yaml") as f:
        raw = yaml.safe_load(f)
    return load_config({**raw, **top}, base_dir=REPO)


def test_datasets_of_paths_rules_and_paper_tables() -> None:
    cfg = _cfg()
    words = ["--configfile", "my.yaml", "--", "results/templering/table.csv",
             "results/paper/table3.csv", "./results/herzjesu25/plots/top_view.png",
             "results/templering/errors.csv"]  # fmt: skip
    assert datasets_of_targets(words, cfg) == ["templering", "shopfacade", "herzjesu25"]
    assert datasets_of_targets(["results/paper/table1.md"], cfg) == ["southbuilding"]
    assert datasets_of_targets(["all_offline_tables"], cfg) == [
        "synthetic",
        "herzjesu25",
        "templering",
    ]
    eight = ["shopfacade", "oldhospital", "heads", "fire", "pumpkin"]
    assert datasets_of_targets(["results/paper/table8.csv"], cfg) == eight
    assert datasets_of_targets(["all_tables"], cfg)[:2] == ["southbuilding", "notredame"]


def test_no_target_is_the_default_target_and_selection_counts() -> None:
    cfg = _cfg(targets=["herzjesu25"], paper_datasets=["heads"])
    assert datasets_of_targets([], cfg) == ["herzjesu25"]
    assert datasets_of_targets(["-n", "--cores", "2"], cfg) == ["herzjesu25"]
    assert datasets_of_targets(["all"], cfg) == ["herzjesu25"]
    assert datasets_of_targets(["all_tables"], cfg) == ["heads"]
    assert datasets_of_targets(["results/paper/table8.csv"], cfg) == ["heads"]
