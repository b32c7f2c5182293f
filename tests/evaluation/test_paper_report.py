"""The comparison tables (descloc.evaluation.paper_report) that set ours beside the paper's
transcribed numbers."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pandas as pd
import pytest
import yaml

from descloc.evaluation.paper_numbers import (
    OFFLINE_DATASETS,
    PAPER_DATASETS,
    PAPER_TABLE8,
    PAPER_TABLES,
    STAT_COLUMNS,
)
from descloc.evaluation.paper_report import (
    render_latex,
    write_offline_tables,
    write_paper_table,
    write_paper_tables,
    write_table8,
)

# ---------------------------------------------------------------- writing the tables

OURS_ROWS = [
    # method, error, median, p25, p50, p75, p90, p95, registered, queries, unit
    ("descriptor_matcher", "position", 0.5, 0.2, 0.5, 1.0, 2.0, 3.0, 90, 103, "m"),
    ("descriptor_matcher", "angle", 2.5, 1.0, 2.5, 5.0, 10.0, 20.0, 90, 103, "deg"),
    ("descriptor_matcher_refined", "position", 0.25, 0.1, 0.25, 0.5, 1.0, 1.5, 85, 103, "m"),
    ("descriptor_matcher_refined", "angle", 1.25, 0.5, 1.25, 2.5, 5.0, 10.0, 85, 103, "deg"),
    ("sfm_baseline", "position", 0.125, 0.05, 0.125, 0.2, 0.3, 0.4, 100, 103, "m"),
    ("sfm_baseline", "angle", 0.375, 0.1, 0.375, 0.5, 0.8, 1.0, 100, 103, "deg"),
]
COLS = ["method", "error", *STAT_COLUMNS, "registered", "queries", "unit"]


def _fake_table_all(path: Path, *, position_unit: str = "m") -> Path:
    rows = [r[:-1] + ((position_unit,) if r[1] == "position" else ("deg",)) for r in OURS_ROWS]
    path.parent.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows, columns=COLS).to_csv(path, index=False)
    return path


def _pick(frame: pd.DataFrame, source: str, error: str, method: str = "descriptor_matcher"):
    r = frame[(frame.source == source) & (frame.error == error) & (frame.method == method)]
    assert len(r) == 1
    return r.iloc[0]


def test_write_paper_tables(tmp_path: Path) -> None:
    shop = _fake_table_all(tmp_path / "results" / "shopfacade" / "table_all.csv")
    ours = {"shopfacade": shop, "heads": tmp_path / "results" / "heads" / "table_all.csv"}
    out = tmp_path / "tables"
    written = write_paper_tables(ours, out)
    stems = [f"table{i}" for i in range(1, 9)]
    assert sorted(written) == sorted(out / f"{s}.{e}" for s in stems for e in ("csv", "md", "tex"))
    assert all(p.is_file() for p in written)

    t3 = pd.read_csv(out / "table3.csv")
    assert len(t3) == 10  # paper, ours, refined, baseline, difference; two errors
    for error, row in (("position", OURS_ROWS[0]), ("angle", OURS_ROWS[1])):
        mine, paper = _pick(t3, "ours", error), _pick(t3, "paper", error)
        diff = _pick(t3, "difference", error)
        base = _pick(t3, "ours", error, "sfm_baseline")
        for i, c in enumerate(STAT_COLUMNS):
            assert mine[c] == pytest.approx(row[2 + i])
            assert paper[c] == PAPER_TABLES["shopfacade"][error][c]
            assert diff[c] == pytest.approx(row[2 + i] - PAPER_TABLES["shopfacade"][error][c])
            assert base[c] == pytest.approx(OURS_ROWS[4 if error == "position" else 5][2 + i])
            refined = _pick(t3, "ours", error, "descriptor_matcher_refined")
            assert refined[c] == pytest.approx(OURS_ROWS[2 if error == "position" else 3][2 + i])
        assert (mine.registered, mine.queries, mine.status) == (90, 103, "ok")
        assert (paper.registered, paper.queries) == (103, 103)
    assert _pick(t3, "difference", "position")["median"] == pytest.approx(0.27)

    md3, tex3 = (out / "table3.md").read_text(), (out / "table3.tex").read_text()
    for text in (md3, tex3):
        # ours, the paper's (as printed), the difference, the baseline, the counts
        for s in ("0.50", "2.50", "17.31", "127.28", "+0.27", "-9.07", "0.12", "90/103"):
            assert s in text, s
        assert "not run" not in text
        assert "Table 3" in text and "Shop Facade" in text

    for n, dataset in enumerate(PAPER_DATASETS, start=1):
        if dataset == "shopfacade":
            continue
        t = pd.read_csv(out / f"table{n}.csv")
        mine = t[t.source != "paper"]
        assert (mine.status == "not run").all(), dataset
        assert mine[list(STAT_COLUMNS)].isna().all().all(), dataset
        paper = t[t.source == "paper"]
        assert paper["median"].tolist() == [
            PAPER_TABLES[dataset]["position"]["median"],
            PAPER_TABLES[dataset]["angle"]["median"],
        ]
        for ext in ("md", "tex"):
            text = (out / f"table{n}.{ext}").read_text()
            assert "not run" in text
            assert f"{PAPER_TABLES[dataset]['position']['p95']:g}" in text
    assert "57/72" in (out / "table2.md").read_text()

    t8 = pd.read_csv(out / "table8.csv")
    assert len(t8) == len(PAPER_TABLE8["methods"]) + 3
    posenet = t8[t8.method.str.startswith("PoseNet")].iloc[0]
    assert (posenet.shopfacade_pos_m, posenet.heads_ang_deg) == (1.46, 6.0)
    paper8 = t8[t8.source == "paper"].iloc[0]
    assert (paper8.oldhospital_pos_m, paper8.pumpkin_ang_deg) == (0.65, 0.66)
    dm = t8[t8.method == "Descriptor-Matcher (ours)"].iloc[0]
    assert (dm.shopfacade_pos_m, dm.shopfacade_ang_deg) == (0.5, 2.5)
    assert math.isnan(dm.heads_pos_m) and "not run" in dm.status and "heads" in dm.status
    sfm = t8[t8.method == "SfM baseline (ours)"].iloc[0]
    assert (sfm.shopfacade_pos_m, sfm.shopfacade_ang_deg) == (0.125, 0.375)
    md8 = (out / "table8.md").read_text()
    for s in ("3.529", "2.411", "Active Search", "0.50", "2.50", "0.12", "0.38", "not run"):
        assert s in md8, s


def test_position_difference_needs_metres(tmp_path: Path) -> None:
    """South Building is in COLMAP's model units: no position difference against the paper's
    metres, but the angle difference is still given."""
    path = _fake_table_all(tmp_path / "sb.csv", position_unit="model units")
    write_paper_tables({"southbuilding": path}, tmp_path)
    t1 = pd.read_csv(tmp_path / "table1.csv")
    dpos, dang = _pick(t1, "difference", "position"), _pick(t1, "difference", "angle")
    assert math.isnan(dpos["median"]) and "not comparable" in dpos.status
    assert dang["median"] == pytest.approx(2.5 - 0.61)
    assert _pick(t1, "ours", "position").unit == "model units"


def test_malformed_table_all_is_an_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("method,error,median\ndescriptor_matcher,position,1\n")
    with pytest.raises(ValueError, match="lacks columns"):
        write_paper_tables({"heads": bad}, tmp_path / "out")


def test_write_offline_tables(tmp_path: Path) -> None:
    path = _fake_table_all(tmp_path / "templering" / "table_all.csv")
    written = write_offline_tables({"templering": path, "synthetic": None}, tmp_path / "out")
    assert sorted(p.name for p in written) == ["offline.csv", "offline.md", "offline.tex"]
    t = pd.read_csv(tmp_path / "out" / "offline.csv")
    assert len(t) == 3 * len(OFFLINE_DATASETS)
    r = t[(t.dataset == "templering") & (t.method == "descriptor_matcher")].iloc[0]
    assert (r.position_median, r.position_p90, r.angle_median_deg, r.angle_p90_deg) == (
        0.5,
        2.0,
        2.5,
        10.0,
    )
    assert (r.registered, r.queries, r.position_unit, r.status) == (90, 103, "m", "ok")
    b = t[(t.dataset == "templering") & (t.method == "sfm_baseline")].iloc[0]
    assert (b.position_median, b.angle_p90_deg, b.registered) == (0.125, 0.8, 100)
    f = t[(t.dataset == "templering") & (t.method == "descriptor_matcher_refined")].iloc[0]
    assert (f.position_median, f.angle_p90_deg, f.registered) == (0.25, 5.0, 85)
    rest = t[t.dataset != "templering"]
    assert (rest.status == "not run").all() and rest.position_median.isna().all()
    for ext in ("md", "tex"):
        text = (tmp_path / "out" / f"offline.{ext}").read_text()
        assert "paper has no numbers" in text
        assert "not run" in text and "herzjesu25" in text
        for s in ("0.50", "2.00", "10.00", "90/103", "100/103", "85/103", "refined"):
            assert s in text, s


def _unescaped_amps(line: str) -> int:
    return len(re.findall(r"(?<!\\)&", line))


def test_latex_and_markdown_are_well_formed(tmp_path: Path) -> None:
    shop = _fake_table_all(tmp_path / "shop.csv")
    written = write_paper_tables({"shopfacade": shop}, tmp_path)
    written += write_offline_tables({"synthetic": shop}, tmp_path)
    texs = [p for p in written if p.suffix == ".tex"]
    assert len(texs) == 9
    for tex in texs:
        lines = tex.read_text().splitlines()
        body = [x for x in lines if not x.startswith("%")]
        assert sum(x.startswith(r"\begin{tabular}") for x in body) == 1, tex
        assert sum(x == r"\end{tabular}" for x in body) == 1, tex
        begin = next(i for i, x in enumerate(body) if x.startswith(r"\begin{tabular}"))
        end = body.index(r"\end{tabular}")
        assert begin < end
        assert body[begin + 1] == r"\toprule" and body[end - 1] == r"\bottomrule"
        ncols = len(re.match(r"\\begin\{tabular\}\{([lcr]+)\}", body[begin]).group(1))
        rows = [x for x in body[begin + 1 : end] if not x.endswith("rule")]
        assert len(rows) >= 3
        for row in rows:
            assert row.endswith(r" \\"), (tex, row)
            assert _unescaped_amps(row) == ncols - 1, (tex, row)
        assert body[end + 1 :] == []
    for md in (p for p in written if p.suffix == ".md"):
        rows = [x for x in md.read_text().splitlines() if x.startswith("|")]
        n = rows[0].count("|")
        assert set(rows[1].strip("|").split("|")) == {"---"}
        assert all(r.count("|") == n for r in rows), md


def test_latex_escapes_special_characters() -> None:
    tex = render_latex(["50% of a_b"], ["A & B", "C"], [["x_1 & y", "10%"]], align="lr")
    rows = [x for x in tex.splitlines() if x.endswith(r" \\")]
    assert [_unescaped_amps(r) for r in rows] == [1, 1]
    assert r"x\_1 \& y & 10\%" in tex and tex.startswith("% 50% of a_b\n")


def test_one_paper_table_needs_only_its_dataset(tmp_path: Path) -> None:
    """Table 3 (Shop Facade) is written from Shop Facade's table_all.csv alone, and table 8
    from whichever of its datasets it is given: the rest is rendered "not run"."""
    shop = _fake_table_all(tmp_path / "shop.csv")
    written = write_paper_table("shopfacade", shop, tmp_path / "a")
    assert [p.name for p in written] == ["table3.csv", "table3.md", "table3.tex"]
    t3 = pd.read_csv(tmp_path / "a" / "table3.csv")
    assert _pick(t3, "ours", "position")["median"] == pytest.approx(OURS_ROWS[0][2])
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [p.name for p in written]

    written = write_table8({"shopfacade": shop}, tmp_path / "b")
    assert [p.name for p in written] == ["table8.csv", "table8.md", "table8.tex"]
    t8 = pd.read_csv(tmp_path / "b" / "table8.csv")
    ours = t8[t8.method == "Descriptor-Matcher (ours)"].iloc[0]
    assert ours["shopfacade_pos_m"] == pytest.approx(OURS_ROWS[0][2])
    assert math.isnan(ours["heads_pos_m"])
    assert ours["status"].startswith("not run: oldhospital, heads, fire, pumpkin")
    md = (tmp_path / "b" / "table8.md").read_text()
    assert "not run on oldhospital, heads, fire, pumpkin" in md


def test_the_tables_say_which_recipe_made_them(tmp_path: Path) -> None:
    """The Descriptor-Matcher's recipe (descloc.localization.methods.recipe) is in each
    table's caption, marked as the paper's or not; one line per dataset where they differ."""
    from descloc.config import load_config
    from descloc.localization import methods

    repo = Path(__file__).resolve().parents[2]
    shipped = yaml.safe_load((repo / "config" / "datasets.yaml").read_text())
    params = load_config(shipped, base_dir=repo).params("herzjesu25")  # the defaults
    ours = methods.recipe(params)
    assert ours == {"localize.keypoint_positions": "observations",
                    "matcher.shortlist": "observations",
                    "localize.covisible_photos": 20,
                    "localize.pose.final_loss_scale_px": 0.5}  # fmt: skip
    shop = _fake_table_all(tmp_path / "shop.csv")
    write_paper_table("shopfacade", shop, tmp_path / "a", ours)
    for ext in ("md", "tex"):
        text = (tmp_path / "a" / f"table3.{ext}").read_text()
        assert "keypoint" in text and "observations" in text and "the paper's: cloud, cca" in text
    paper = dict(methods.PAPER_RECIPE)
    write_table8({"shopfacade": shop}, tmp_path / "b", {"shopfacade": paper, "heads": ours})
    md = (tmp_path / "b" / "table8.md").read_text()
    assert "on shopfacade: localize.keypoint_positions cloud" in md and "(the paper's recipe)" in md
    assert "on heads: localize.keypoint_positions observations" in md
    write_offline_tables({"templering": shop}, tmp_path / "c", {"templering": paper})
    assert "(the paper's recipe)" in (tmp_path / "c" / "offline.md").read_text()
