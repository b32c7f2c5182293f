"""The comparison tables that set our results beside the paper's published numbers
(:mod:`descloc.evaluation.paper_numbers`), as csv, Markdown and LaTeX (docs/evaluation.md).

Our side comes from ``results/{dataset}/table_all.csv`` (written by the evaluate step,
:mod:`descloc.steps.evaluate`): columns ``method, error, median, p25, p50, p75, p90, p95,
registered, queries, unit``; rows ``error`` in {position, angle} for the methods
``descriptor_matcher`` and ``sfm_baseline``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from descloc.evaluation.paper_numbers import (
    ERRORS,
    OFFLINE_DATASETS,
    PAPER_DATASETS,
    PAPER_TABLE8,
    PAPER_TABLES,
    STAT_COLUMNS,
)
from descloc.localization import methods
from descloc.utils.io import write_csv, write_text

#: Display headers of STAT_COLUMNS.
STAT_HEADERS = ("Median", "P25", "P50", "P75", "P90", "P95")
OURS_COLUMNS = ("method", "error", *STAT_COLUMNS, "registered", "queries", "unit")
NOT_RUN = "not run"
DASH = "\u2014"
# the methods the paper's tables compare: the shipped ones, in their order (an installed one
# has its own table.csv and table_all.csv, not a row here)
SHIPPED = tuple(m.name for m in methods.BUILT_IN)


# ---------------------------------------------------------------- reading our results


def read_ours(path: Path | str | None) -> pd.DataFrame | None:
    """Our ``table_all.csv``, or None when ``path`` is None or the file does not exist (the
    dataset has not been run yet). A file that exists but lacks columns is an error."""
    if path is None or not Path(path).is_file():
        return None
    frame = pd.read_csv(path)
    missing = [c for c in OURS_COLUMNS if c not in frame.columns]
    if missing:
        raise ValueError(f"{path}: table_all.csv lacks columns {missing}")
    return frame


def _our_row(frame: pd.DataFrame | None, method: str, error: str) -> dict[str, Any] | None:
    if frame is None:
        return None
    rows = frame[(frame["method"] == method) & (frame["error"] == error)]
    if rows.empty:
        return None
    if len(rows) > 1:
        raise ValueError(f"table_all.csv has {len(rows)} rows for method={method} error={error}")
    r = rows.iloc[0]
    out: dict[str, Any] = {c: _float(r[c]) for c in STAT_COLUMNS}
    out["registered"] = _int(r["registered"])
    out["queries"] = _int(r["queries"])
    out["unit"] = str(r["unit"])
    return out


def _float(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _int(v: Any) -> int | None:
    f = _float(v)
    return None if math.isnan(f) else int(f)


# ---------------------------------------------------------------- formatting


def _fmt(v: float | None, *, signed: bool = False) -> str:
    """Display a measured value: two decimals from 1 up, two significant digits below 1."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return DASH
    a = abs(v)
    if a == 0:
        decimals = 2
    elif a >= 1:
        decimals = 2
    else:
        decimals = min(6, 1 - math.floor(math.log10(a)))
    return f"{v:+.{decimals}f}" if signed else f"{v:.{decimals}f}"


def _fmt_paper(v: float | None) -> str:
    """Display a paper value as printed (bar trailing zeros)."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return DASH
    return f"{v:g}"


def _fmt_count(registered: int | None, queries: int | None, all_registered: bool = False) -> str:
    if registered is None and queries is None:
        return "all" if all_registered else DASH
    r = DASH if registered is None else str(registered)
    q = DASH if queries is None else str(queries)
    return f"{r}/{q}"


def _tex_escape(s: str) -> str:
    repl = {
        "\\": r"\textbackslash{}",
        "&": r"\&",
        "%": r"\%",
        "$": r"\$",
        "#": r"\#",
        "_": r"\_",
        "{": r"\{",
        "}": r"\}",
        "~": r"\textasciitilde{}",
        "^": r"\textasciicircum{}",
        DASH: "---",
        "\u2212": "$-$",
    }
    return "".join(repl.get(ch, ch) for ch in s)


def _md_escape(s: str) -> str:
    return s.replace("|", r"\|")


def render_markdown(
    caption: Sequence[str], header: Sequence[str], rows: Sequence[Sequence[str]]
) -> str:
    """A GitHub-Markdown table preceded by its caption lines."""
    lines = [*(f"{c}  " for c in caption)] if caption else []
    if lines:
        lines[-1] = lines[-1].rstrip()
        lines.append("")
    lines.append("| " + " | ".join(_md_escape(h) for h in header) + " |")
    lines.append("|" + "|".join("---" for _ in header) + "|")
    for row in rows:
        lines.append("| " + " | ".join(_md_escape(c) for c in row) + " |")
    return "\n".join(lines) + "\n"


def render_latex(
    caption: Sequence[str],
    header: Sequence[str],
    rows: Sequence[Sequence[str]],
    *,
    align: str,
    rule_after: Sequence[int] = (),
) -> str:
    """A booktabs ``tabular`` (needs ``\\usepackage{booktabs}``); caption lines as comments.
    ``rule_after``: row indices followed by a ``\\midrule``."""
    assert len(align) == len(header)
    out = [f"% {c}" for c in caption]
    out.append(f"\\begin{{tabular}}{{{align}}}")
    out.append(r"\toprule")
    out.append(" & ".join(_tex_escape(h) for h in header) + r" \\")
    out.append(r"\midrule")
    for i, row in enumerate(rows):
        assert len(row) == len(header)
        out.append(" & ".join(_tex_escape(c) for c in row) + r" \\")
        if i in rule_after and i != len(rows) - 1:
            out.append(r"\midrule")
    out.append(r"\bottomrule")
    out.append(r"\end{tabular}")
    return "\n".join(out) + "\n"


def _write_all(
    out_dir: Path,
    stem: str,
    frame: pd.DataFrame,
    caption: Sequence[str],
    header: Sequence[str],
    rows: Sequence[Sequence[str]],
    *,
    align: str,
    rule_after: Sequence[int] = (),
) -> list[Path]:
    out_dir = Path(out_dir)
    return [
        write_csv(out_dir / f"{stem}.csv", frame),
        write_text(out_dir / f"{stem}.md", render_markdown(caption, header, rows)),
        write_text(
            out_dir / f"{stem}.tex",
            render_latex(caption, header, rows, align=align, rule_after=rule_after),
        ),
    ]


# ---------------------------------------------------------------- tables 1-7

TABLE_CSV_COLUMNS = (
    "table",
    "dataset",
    "row",
    "source",
    "method",
    "error",
    *STAT_COLUMNS,
    "registered",
    "queries",
    "unit",
    "status",
)
ROW_LABELS = {
    "paper": "paper Descriptor-Matcher",
    "ours": "ours Descriptor-Matcher",
    "refined": "ours Descriptor-Matcher, refined",
    "baseline": "ours SfM baseline",
    "difference": "ours - paper",
}


def paper_table_frame(dataset: str, ours: pd.DataFrame | None) -> pd.DataFrame:
    """Rows of table N for ``dataset``, for position then angle: the paper's Descriptor-Matcher,
    ours, our SfM baseline, and ours - paper. Our cells are NaN with status "not run" where we
    have no result. The position difference is NaN where our unit is not metres (the paper's)."""
    spec = PAPER_TABLES[dataset]
    records: list[dict[str, Any]] = []
    for error in ERRORS:
        paper_unit = "m" if error == "position" else "deg"
        paper_vals = spec[error]
        base = {"table": spec["table"], "dataset": dataset, "error": error}
        records.append(
            {
                **base,
                "row": ROW_LABELS["paper"],
                "source": "paper",
                "method": methods.PAPER,
                **paper_vals,
                "registered": spec["registered"],
                "queries": spec["queries"],
                "unit": paper_unit,
                "status": "all registered" if spec["all_registered"] else "",
            }
        )
        mine: dict[str, dict[str, Any] | None] = {m: _our_row(ours, m, error) for m in SHIPPED}
        for method, key in ((methods.PAPER, "ours"), (methods.REFINED, "refined"),
                            (methods.BASELINE, "baseline")):  # fmt: skip
            r = mine[method]
            records.append(
                {
                    **base,
                    "row": ROW_LABELS[key],
                    "source": "ours",
                    "method": method,
                    **(
                        {c: r[c] for c in (*STAT_COLUMNS, "registered", "queries", "unit")}
                        if r
                        else dict.fromkeys(STAT_COLUMNS, math.nan)
                    ),
                    "status": _status(r),
                }
            )
        r = mine[methods.PAPER]
        diff = dict.fromkeys(STAT_COLUMNS, math.nan)
        if r is None:
            status = NOT_RUN
        elif r["unit"] != paper_unit:
            status = f"not comparable: ours in {r['unit']}, paper in {paper_unit}"
        else:
            diff = {c: r[c] - paper_vals[c] for c in STAT_COLUMNS}
            status = _status(r)
        records.append(
            {
                **base,
                "row": ROW_LABELS["difference"],
                "source": "difference",
                "method": methods.PAPER,
                **diff,
                "unit": paper_unit,
                "status": status,
            }
        )
    frame = pd.DataFrame.from_records(records, columns=list(TABLE_CSV_COLUMNS))
    for c in ("registered", "queries"):
        frame[c] = frame[c].astype("Int64")
    return frame


def _status(r: dict[str, Any] | None) -> str:
    if r is None:
        return NOT_RUN
    if r["registered"] == 0:
        return "no query registered"
    return "ok"


def _paper_table_display(dataset: str, frame: pd.DataFrame) -> tuple[list[str], list[list[str]]]:
    spec = PAPER_TABLES[dataset]
    header = ["Row", "Error", *STAT_HEADERS, "Registered", "Unit", "Note"]
    rows = []
    for rec in frame.to_dict("records"):
        src = rec["source"]
        if src == "paper":
            cells = [_fmt_paper(rec[c]) for c in STAT_COLUMNS]
            count = _fmt_count(spec["registered"], spec["queries"], spec["all_registered"])
        elif src == "difference":
            cells = [_fmt(rec[c], signed=True) for c in STAT_COLUMNS]
            count = ""
        else:
            cells = [_fmt(rec[c]) for c in STAT_COLUMNS]
            count = _fmt_count(_na(rec["registered"]), _na(rec["queries"]))
        unit = rec["unit"] if isinstance(rec["unit"], str) else DASH
        note = "" if rec["status"] == "ok" else rec["status"]
        rows.append([rec["row"], rec["error"], *cells, count, unit, note])
    return header, rows


def _na(v: Any) -> int | None:
    return None if v is None or pd.isna(v) else int(v)


def _paper_caption(dataset: str, ours_path: Path | None, ours: pd.DataFrame | None) -> list[str]:
    spec = PAPER_TABLES[dataset]
    lo, hi = spec["lines"]["table"]
    lines = [
        f'Table {spec["table"]}: {spec["name"]} ({dataset}). Paper: "{spec["caption"]}" '
        f"(paper lines {lo}-{hi}). Nearest-rank percentiles over registered queries.",
    ]
    if ours is None:
        where = f" ({ours_path})" if ours_path is not None else ""
        lines.append(f"Ours: {NOT_RUN}{where}.")
    else:
        lines.append(f"Ours: {ours_path}. Difference = ours - paper.")
    return lines


def _recipe_lines(recipes: Mapping[str, Mapping[str, Any]] | None) -> list[str]:
    """The caption's line(s) saying which Descriptor-Matcher recipe made our rows, per
    dataset (one line where they share it)."""
    if not recipes:
        return []
    texts = {d: methods.recipe_text(r) for d, r in recipes.items()}
    if len(set(texts.values())) == 1:
        return [f"Our {methods.label(methods.PAPER)}: {next(iter(texts.values()))}."]
    return [f"Our {methods.label(methods.PAPER)} on {d}: {t}." for d, t in texts.items()]


def write_paper_table(
    dataset: str,
    ours: Path | None,
    out_dir: Path,
    recipe: Mapping[str, Any] | None = None,
) -> list[Path]:
    """Write the paper's table of ``dataset`` (one of tables 1-7) with ours beside it as
    ``table{n}.csv``, ``.md`` and ``.tex`` in ``out_dir``. ``ours`` is the dataset's
    ``table_all.csv`` (None or a missing file: not run); ``recipe``
    (:func:`~descloc.localization.methods.recipe`) goes in the caption. Returns the written
    paths."""
    path = Path(ours) if ours is not None else None
    mine = read_ours(path)
    frame = paper_table_frame(dataset, mine)
    header, rows = _paper_table_display(dataset, frame)
    return _write_all(
        Path(out_dir),
        f"table{PAPER_TABLES[dataset]['table']}",
        frame,
        _paper_caption(dataset, path, mine) + _recipe_lines(recipe and {dataset: recipe}),
        header,
        rows,
        align="ll" + "r" * len(STAT_COLUMNS) + "lll",
        rule_after=(3,),
    )


def write_table8(
    ours: Mapping[str, Path | None],
    out_dir: Path,
    recipes: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[Path]:
    """Write table 8 (the paper's comparison with published methods, medians) with our rows
    as ``table8.csv``, ``.md`` and ``.tex`` in ``out_dir``. ``ours`` maps dataset -> its
    ``table_all.csv``; a dataset absent from it, or mapped to None or a missing file, is
    rendered "not run". ``recipes`` (dataset -> its recipe) go in the caption."""
    frames = {}
    for dataset in PAPER_TABLE8["datasets"]:
        path = ours.get(dataset)
        frames[dataset] = read_ours(Path(path) if path is not None else None)
    return _write_table8(frames, Path(out_dir), _recipe_lines(recipes))


def write_paper_tables(ours: Mapping[str, Path | None], out_dir: Path) -> list[Path]:
    """Write ``table1``..``table7`` (:func:`write_paper_table`) and ``table8``
    (:func:`write_table8`) in ``out_dir``. ``ours`` maps dataset -> its ``table_all.csv``
    (None, absent or a missing file: not run yet). Returns the written paths."""
    written: list[Path] = []
    for dataset in PAPER_DATASETS:
        written += write_paper_table(dataset, ours.get(dataset), out_dir)
    return written + write_table8(ours, out_dir)


# ---------------------------------------------------------------- table 8


def table8_frame(ours: Mapping[str, pd.DataFrame | None]) -> pd.DataFrame:
    """One row per published method (medians as printed), the paper's row, our
    Descriptor-Matcher row and our SfM baseline row; columns ``{dataset}_pos_m`` and
    ``{dataset}_ang_deg`` per dataset of table 8; ``status`` names datasets not run."""
    datasets = PAPER_TABLE8["datasets"]
    records: list[dict[str, Any]] = []

    def add(
        name: str, source: str, kind: str, medians: Mapping[str, tuple[float, float]]
    ) -> dict[str, Any]:
        rec: dict[str, Any] = {"method": name, "source": source, "type": kind}
        for d in datasets:
            pos, ang = medians.get(d, (math.nan, math.nan))
            rec[f"{d}_pos_m"], rec[f"{d}_ang_deg"] = pos, ang
        return rec

    for name, m in PAPER_TABLE8["methods"].items():
        rec = add(f"{name} ({m['venue']})", "published", m["type"], m["medians"])
        records.append({**rec, "status": "as printed in the paper"})
    p = PAPER_TABLE8["paper"]
    records.append({**add(p["name"], "paper", p["type"], p["medians"]), "status": ""})
    for method in (methods.PAPER, methods.BASELINE):
        label = f"{methods.label(method)} (ours)"
        medians: dict[str, tuple[float, float]] = {}
        missing, units = [], []
        for d in datasets:
            pos = _our_row(ours.get(d), method, "position")
            ang = _our_row(ours.get(d), method, "angle")
            if pos is None or ang is None:
                missing.append(d)
                continue
            medians[d] = (pos["median"], ang["median"])
            if pos["unit"] != "m":
                units.append(f"{d} position in {pos['unit']}")
        notes = [f"{NOT_RUN}: {', '.join(missing)}"] if missing else []
        notes += units
        kind = methods.get(method).kind
        records.append({**add(label, "ours", kind, medians), "status": "; ".join(notes) or "ok"})
    columns = ["method", "source", "type"]
    for d in datasets:
        columns += [f"{d}_pos_m", f"{d}_ang_deg"]
    return pd.DataFrame.from_records(records, columns=[*columns, "status"])


def _write_table8(
    ours: Mapping[str, pd.DataFrame | None], out_dir: Path, recipe_lines: Sequence[str] = ()
) -> list[Path]:
    frame = table8_frame(ours)
    datasets = PAPER_TABLE8["datasets"]
    header = ["Method", "Type"]
    for d in datasets:
        name = PAPER_TABLES[d]["name"]
        header += [f"{name} pos (m)", f"{name} ang (deg)"]
    header.append("Note")
    rows = []
    for rec in frame.to_dict("records"):
        f = _fmt if rec["source"] == "ours" else _fmt_paper
        cells = []
        for d in datasets:
            cells += [f(rec[f"{d}_pos_m"]), f(rec[f"{d}_ang_deg"])]
        note = "" if rec["status"] in ("ok", "as printed in the paper") else rec["status"]
        rows.append([rec["method"], rec["type"], *cells, note])
    lo, hi = PAPER_TABLE8["lines"]["table"]
    caption = [
        f'Table 8: "{PAPER_TABLE8["caption"]}" (paper lines {lo}-{hi}); medians, '
        "position m / rotation deg; published methods as the paper prints them.",
    ]
    not_run = [d for d in datasets if ours.get(d) is None]
    if not_run:
        caption.append(f"Ours: {NOT_RUN} on {', '.join(not_run)}.")
    caption += recipe_lines
    n_published = len(PAPER_TABLE8["methods"])
    return _write_all(
        out_dir,
        "table8",
        frame,
        caption,
        header,
        rows,
        align="ll" + "r" * (2 * len(datasets)) + "l",
        rule_after=(n_published - 1, n_published),
    )


# ---------------------------------------------------------------- offline datasets

OFFLINE_COLUMNS = (
    "dataset",
    "method",
    "position_median",
    "position_p90",
    "position_unit",
    "angle_median_deg",
    "angle_p90_deg",
    "registered",
    "queries",
    "status",
)


def offline_frame(ours: Mapping[str, pd.DataFrame | None]) -> pd.DataFrame:
    """Per offline dataset and method: position and angle median and P90, registered/queries."""
    records = []
    for d in OFFLINE_DATASETS:
        for method in SHIPPED:
            pos = _our_row(ours.get(d), method, "position")
            ang = _our_row(ours.get(d), method, "angle")
            rec: dict[str, Any] = {"dataset": d, "method": method}
            if pos is None or ang is None:
                rec.update(
                    position_median=math.nan,
                    position_p90=math.nan,
                    position_unit=None,
                    angle_median_deg=math.nan,
                    angle_p90_deg=math.nan,
                    registered=None,
                    queries=None,
                    status=NOT_RUN,
                )
            else:
                rec.update(
                    position_median=pos["median"],
                    position_p90=pos["p90"],
                    position_unit=pos["unit"],
                    angle_median_deg=ang["median"],
                    angle_p90_deg=ang["p90"],
                    registered=pos["registered"],
                    queries=pos["queries"],
                    status=_status(pos),
                )
            records.append(rec)
    frame = pd.DataFrame.from_records(records, columns=list(OFFLINE_COLUMNS))
    for c in ("registered", "queries"):
        frame[c] = frame[c].astype("Int64")
    return frame


def write_offline_tables(
    ours: Mapping[str, Path | None],
    out_dir: Path,
    recipes: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[Path]:
    """Write ``offline.csv``, ``offline.md`` and ``offline.tex`` for the offline datasets
    (synthetic, herzjesu25, templering): both methods' medians and P90, registered/queries;
    ``recipes`` (dataset -> its recipe) go in the caption."""
    frames = {}
    for d in OFFLINE_DATASETS:
        path = ours.get(d)
        frames[d] = read_ours(Path(path) if path is not None else None)
    frame = offline_frame(frames)
    header = [
        "Dataset",
        "Method",
        "Pos. median",
        "Pos. P90",
        "Unit",
        "Ang. median (deg)",
        "Ang. P90 (deg)",
        "Registered",
        "Note",
    ]
    rows = []
    for rec in frame.to_dict("records"):
        rows.append(
            [
                rec["dataset"],
                methods.label(rec["method"]),
                _fmt(rec["position_median"]),
                _fmt(rec["position_p90"]),
                rec["position_unit"] if isinstance(rec["position_unit"], str) else DASH,
                _fmt(rec["angle_median_deg"]),
                _fmt(rec["angle_p90_deg"]),
                _fmt_count(_na(rec["registered"]), _na(rec["queries"])),
                "" if rec["status"] == "ok" else rec["status"],
            ]
        )
    caption = [
        "Offline datasets (synthetic, herzjesu25, templering): our results only; "
        "the paper has no numbers for these datasets, so there is no paper row or difference.",
    ]
    not_run = [d for d in OFFLINE_DATASETS if frames[d] is None]
    if not_run:
        caption.append(f"{NOT_RUN.capitalize()}: {', '.join(not_run)}.")
    caption += _recipe_lines(recipes)
    return _write_all(
        out_dir,
        "offline",
        frame,
        caption,
        header,
        rows,
        align="ll" + "rrlrrl" + "l",
        rule_after=tuple(range(len(SHIPPED) - 1, len(rows), len(SHIPPED))),
    )
