"""The workflow's own outputs, where a run has written them: every results/*/table.csv must
be the nearest-rank percentiles of its errors.csv, recomputed here independently. CI runs the
reduced synthetic scene end to end first (config/ci.yaml), then this test."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

REPO = Path(__file__).resolve().parents[2]
TABLES = sorted((REPO / "results").glob("*/table.csv"))


@pytest.mark.skipif(not TABLES, reason="no results/*/table.csv: run the workflow first")
@pytest.mark.parametrize("table_path", TABLES, ids=[p.parent.name for p in TABLES])
def test_table_is_recomputed_from_errors(table_path: Path) -> None:
    errors = pd.read_csv(table_path.parent / "errors.csv")
    dm = errors[errors.method == "descriptor_matcher"]
    assert len(dm) > 0
    table = pd.read_csv(table_path).set_index("error")
    reg = dm[dm.registered.astype(str).str.lower() == "true"]
    for row, col in (("position", "position_error"), ("angle", "rotation_error_deg")):
        v = sorted(float(x) for x in reg[col])
        assert table.loc[row, "registered"] == len(v) and table.loc[row, "queries"] == len(dm)
        if not v:
            continue
        n = len(v)
        mid = (v[(n - 1) // 2] + v[n // 2]) / 2
        assert table.loc[row, "median"] == pytest.approx(mid, rel=1e-9, abs=1e-12)
        for p in (25, 50, 75, 90, 95):
            want = v[max(1, math.ceil(p * n / 100)) - 1]
            assert table.loc[row, f"p{p}"] == pytest.approx(want, rel=1e-9, abs=1e-12), (row, p)
    assert np.isfinite(table.loc["position", "median"]) or len(reg) == 0


REFINED = sorted((REPO / "results").glob("*/localize/descriptor_matcher_refined/poses.csv"))


@pytest.mark.skipif(not REFINED, reason="no refined poses in results/: run the workflow first")
@pytest.mark.parametrize("path", REFINED, ids=[p.parents[2].name for p in REFINED])
def test_refined_poses_extend_the_descriptor_matchers(path: Path) -> None:
    """The refined method reuses the Descriptor-Matcher's output: the same queries, registered
    only where the Descriptor-Matcher registered them, each taking longer by the refinement;
    its rows in table_all.csv count what its poses.csv registered."""
    refined = pd.read_csv(path, dtype={"image": str}).set_index("image")
    dm = pd.read_csv(path.parents[1] / "descriptor_matcher" / "poses.csv", dtype={"image": str})
    dm = dm.set_index("image")
    assert sorted(refined.index) == sorted(dm.index)
    reg = refined.registered.astype(str).str.lower() == "true"
    dm_reg = dm.registered.astype(str).str.lower() == "true"
    assert not (reg & ~dm_reg.reindex(refined.index)).any()
    longer = refined.seconds[reg] > dm.seconds.reindex(refined.index)[reg]
    assert longer.all()
    table = pd.read_csv(path.parents[2] / "table_all.csv")
    rows = table[table.method == "descriptor_matcher_refined"].set_index("error")
    assert rows.loc["position", "registered"] == reg.sum()
    assert rows.loc["position", "queries"] == len(refined)
