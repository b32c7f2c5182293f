"""Step ``align_scan`` runs open3d's registration on the rule's threads, and on one under
``deterministic: true`` (on several, open3d's RANSAC is not repeatable with the seed)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from fixtures.options import step_options

from descloc.pointcloud.registration import registration_options

REPO = Path(__file__).resolve().parents[2]


def test_the_registration_runs_on_the_rules_threads_or_on_one_when_deterministic() -> None:
    params = {"align": step_options()["align"], "deterministic": False}
    assert registration_options(params, seed=0, threads=4).threads == 4
    assert registration_options({**params, "deterministic": True}, seed=0, threads=4).threads == 1
    with pytest.raises(ValueError, match="threads must be at least 1"):
        registration_options(params, seed=0, threads=0)


def test_rule_align_scan_gives_its_step_the_deterministic_switch() -> None:
    """The step reads ``options["deterministic"]``: the rule's params must carry it (and so
    a change of it re-runs the rule)."""
    text = (REPO / "workflow" / "rules" / "align_scan.smk").read_text()
    rule = re.search(r"^rule align_scan:\n((?:[ \t]+.*\n|\n)*)", text, re.M)
    assert rule is not None
    assert re.search(r'options=step_options\([^)]*"deterministic"', rule.group(1))
