"""The paper's transcribed tables (descloc.evaluation.paper_numbers) against the medians in
docs/evaluation.md, SPEC.md's table and the paper's own text, where those are available."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from descloc.evaluation.paper_numbers import (
    PAPER_DATASETS,
    PAPER_TABLE8,
    PAPER_TABLES,
    STAT_COLUMNS,
)

#: The paper's text relative to the shared folder (used when $DESCLOC_PAPER is not set).
PAPER_FILE = "paper/000_78659839a2ad300c.txt"

# docs/evaluation.md, "paper median (m / deg)".
SPEC_MEDIANS = {
    "southbuilding": (0.12, 0.61),
    "notredame": (4.04, 4.10),
    "shopfacade": (0.23, 1.60),
    "oldhospital": (0.65, 1.14),
    "heads": (0.01, 1.82),
    "fire": (0.02, 1.56),
    "pumpkin": (0.01, 0.66),
}
SPEC_NAMES = {
    "South Building": "southbuilding",
    "Notre Dame": "notredame",
    "Shop Facade": "shopfacade",
    "Old Hospital": "oldhospital",
    "Heads": "heads",
    "Fire": "fire",
    "Pumpkin": "pumpkin",
}


@pytest.fixture
def paper_text(shared: Path) -> Path:
    """The paper's text: $DESCLOC_PAPER, else the shared folder's PAPER_FILE; skip without it."""
    env = os.environ.get("DESCLOC_PAPER")
    paper = Path(env) if env else shared / PAPER_FILE
    if not paper.is_file():
        source = "$DESCLOC_PAPER" if env else "the shared folder: $DESCLOC_SHARED or ../shared"
        pytest.skip(
            f"the paper's text not found at {paper} ({source}); set DESCLOC_PAPER to its file"
        )
    return paper


# ---------------------------------------------------------------- transcription


def test_transcribed_medians_match_spec() -> None:
    assert list(PAPER_TABLES) == list(PAPER_DATASETS) == list(SPEC_MEDIANS)
    for i, (dataset, (pos, ang)) in enumerate(SPEC_MEDIANS.items(), start=1):
        t = PAPER_TABLES[dataset]
        assert t["table"] == i
        assert t["position"]["median"] == pos, dataset
        assert t["angle"]["median"] == ang, dataset
        for error in ("position", "angle"):
            row = t[error]
            assert list(row) == list(STAT_COLUMNS)
            assert row["median"] == row["p50"], (dataset, error)  # the paper prints both
            vals = [row[c] for c in STAT_COLUMNS[1:]]
            assert vals == sorted(vals), (dataset, error)  # percentiles never decrease
    assert (PAPER_TABLES["notredame"]["registered"], PAPER_TABLES["notredame"]["queries"]) == (
        57,
        72,
    )
    # Table 8's own row repeats the medians of tables 3-7.
    for dataset, (pos, ang) in PAPER_TABLE8["paper"]["medians"].items():
        assert (pos, ang) == SPEC_MEDIANS[dataset]
    assert tuple(PAPER_TABLE8["datasets"]) == (
        "shopfacade",
        "oldhospital",
        "heads",
        "fire",
        "pumpkin",
    )
    for m in PAPER_TABLE8["methods"].values():
        assert set(m["medians"]) == set(PAPER_TABLE8["datasets"])


def test_transcribed_medians_match_spec_file(shared: Path) -> None:
    """The same medians read from SPEC.md's section 4 table itself (where it is present)."""
    spec = shared / "SPEC.md"
    if not spec.is_file():
        pytest.skip(
            f"{spec} not found: SPEC.md lives in the shared folder ($DESCLOC_SHARED, or ../shared "
            "beside the project)"
        )
    found = {}
    for line in spec.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 3:
            continue
        name = next((k for k in SPEC_NAMES if cells[0].startswith(k)), None)
        m = re.match(r"([\d.]+) / ([\d.]+)", cells[2])
        if name and m:
            found[SPEC_NAMES[name]] = (float(m.group(1)), float(m.group(2)))
    assert len(found) == 7
    for dataset, (pos, ang) in found.items():
        assert PAPER_TABLES[dataset]["position"]["median"] == pos
        assert PAPER_TABLES[dataset]["angle"]["median"] == ang


def _numbers(line: str) -> list[float]:
    """Numbers after the row label of a LaTeX table row ('0 .008' is the paper's typo)."""
    body = line.split("&", 1)[1]
    return [float(s.replace(" ", "")) for s in re.findall(r"\d+ ?\.\d+|\d+", body)]


def test_transcription_matches_paper_source_lines(paper_text: Path) -> None:
    """Every transcribed row equals the numbers on the paper line its comment names."""
    lines = paper_text.read_text().splitlines()
    for dataset, t in PAPER_TABLES.items():
        lo, hi = t["lines"]["table"]
        assert lines[lo - 1].startswith(r"\begin{table")
        assert lines[hi - 1].startswith(r"\end{table")
        for error in ("position", "angle"):
            line = lines[t["lines"][error] - 1]
            assert ("Position" if error == "position" else "Angle") in line
            assert _numbers(line) == [t[error][c] for c in STAT_COLUMNS], (dataset, error)
        caption = next(x for x in lines[lo - 1 : hi] if r"\caption" in x)
        assert t["name"] in caption
        assert re.sub(r"\s*\\cite\{[^}]*\}", "", caption).count(t["caption"]) == 1
        text = lines[t["lines"]["registration"] - 1]
        assert f"Table {t['table']}" in text
        if t["queries"] is not None:
            assert str(t["queries"]) in text
    assert r"\label{tab:comparison}" in lines[PAPER_TABLE8["lines"]["table"][1] - 2]
    published = list(PAPER_TABLE8["methods"].values())
    for dataset in PAPER_TABLE8["datasets"]:
        line = lines[PAPER_TABLE8["lines"][dataset] - 1]
        assert PAPER_TABLES[dataset]["name"] in line
        expected = [v for m in published for v in m["medians"][dataset]]
        expected += list(PAPER_TABLE8["paper"]["medians"][dataset])
        assert _numbers(line) == expected, dataset
