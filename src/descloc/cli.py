"""Command-line helpers: ``python -m descloc.cli summary`` prints where the results are, with
their numbers and units;
``python -m descloc.cli localize`` localizes new photos against a trained map
(:mod:`descloc.cli_localize`)."""

from __future__ import annotations

import argparse
import contextlib
import difflib
import math
import re
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

from descloc import cli_localize
from descloc.config import load_config
from descloc.data import units_of
from descloc.errors import InputError
from descloc.evaluation.metrics import TABLE_COLUMNS, round_significant
from descloc.paths import DatasetPaths
from descloc.steps.evaluate import MAIN_METHOD
from descloc.utils.io import read_json


def amount(value: float, unit: str) -> str:
    """``value`` to table.csv's significant figures, with its unit: "0.0458 m", "0.223 deg",
    "1.02 s" (a missing value: "n/a")."""
    return f"{round_significant(value):g} {unit}" if math.isfinite(value) else "n/a"


def _percentiles(row: pd.Series) -> str:
    """A table row's p25..p95 to table.csv's significant figures, then its unit."""
    return "/".join(f"{round_significant(row[c]):g}" for c in TABLE_COLUMNS[1:]) + f" {row.unit}"


def _one_line(text: object) -> str:
    """``text`` on one line (pandas' and json's messages can hold line breaks)."""
    return " ".join(str(text).split())


@contextlib.contextmanager
def _reading(path: Path) -> Iterator[None]:
    """Turn what a malformed result file raises while it is read and printed (a missing
    entry, a value of the wrong type) into an InputError naming ``path``."""
    try:
        yield
    except InputError:
        raise
    except KeyError as e:
        raise InputError(f"{path}: malformed (no entry {e})") from None
    except (TypeError, ValueError, AttributeError, IndexError) as e:
        raise InputError(f"{path}: malformed ({_one_line(e)})") from None


def _json(path: Path) -> dict[str, Any]:
    """A result file's JSON object; a truncated or garbage file is an InputError naming it."""
    try:
        return read_json(path, "result file")
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not valid JSON ({e})") from None


def _csv(path: Path, columns: list[str], numeric: Sequence[str] = ()) -> pd.DataFrame:
    """A result table with at least ``columns``, whose ``numeric`` columns hold a number in
    every row; a truncated, garbage or incomplete table is an InputError naming it."""
    try:
        df = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, ValueError) as e:
        raise InputError(f"{path}: not a readable CSV table ({_one_line(e)})") from None
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise InputError(f"{path}: malformed (no column {missing[0]!r}; expected {columns})")
    for col in numeric:
        values = pd.to_numeric(df[col], errors="coerce")
        bad = values.isna()
        if bad.any():
            i = int(bad.to_numpy().nonzero()[0][0])
            value = df[col].iloc[i]
            what = "missing: a truncated file?" if pd.isna(value) else f"{value!r}, not a number"
            raise InputError(f"{path}:{i + 2}: malformed ({col} {what})")
        df[col] = values
    return df


def _table(path: Path) -> pd.DataFrame:
    """A percentile table (table.csv or table_all.csv): every method with one position and
    one angle row, counts in every row."""
    columns = ["error", *TABLE_COLUMNS, "registered", "queries", "unit"]
    table = _csv(path, columns, ["registered", "queries"])
    if "method" not in table.columns:  # a table.csv written before it named its method
        table = table.assign(method=MAIN_METHOD)
    if table.empty:
        raise InputError(f"{path}: malformed (no rows: a truncated file?)")
    for method, rows in table.groupby("method", sort=False):
        if sorted(rows.error.astype(str)) != ["angle", "position"]:
            raise InputError(
                f"{path}: malformed (method {method!r} has rows {rows.error.tolist()}, expected "
                "one position and one angle row: a truncated file?)"
            )
    return table


def method_lines(table: pd.DataFrame, poses: Callable[[str], Path]) -> list[str]:
    """One line per method of a percentile table (``table_all.csv``, or a ``table.csv``,
    which has the Descriptor-Matcher's rows only), each number with its unit (the table's
    ``unit`` column: metres or model units for positions, degrees for rotations), and the
    median time per query from the method's ``poses(method)`` where it exists."""
    lines = []
    for method, rows in table.groupby("method", sort=False):
        rows = rows.set_index("error")
        pos, ang = rows.loc["position"], rows.loc["angle"]
        text = f"{method}: {int(pos.registered)}/{int(pos.queries)} queries registered"
        if pos.registered:
            text += f"; median {amount(pos['median'], pos.unit)}, {amount(ang['median'], ang.unit)}"
            text += f"; {'/'.join(TABLE_COLUMNS[1:])} {_percentiles(pos)}, {_percentiles(ang)}"
        path = poses(str(method))
        if path.is_file():
            seconds = _csv(path, ["seconds"], ["seconds"]).seconds
            if len(seconds):
                text += f"; median {amount(float(seconds.median()), 's')} per query"
        lines.append(text)
    return lines


def summary(root: Path, names: list[str] | None = None, targets: list[str] | None = None) -> int:
    """Print, per target dataset (or ``names``, or the datasets that the snakemake command
    line ``targets`` builds: :func:`datasets_of_targets`), where the results the workflow
    wrote are and their headline numbers, each with its unit (the dataset's for positions and
    lengths: metres, or model units for COLMAP's arbitrary scale; degrees; seconds)."""
    config = root / "config" / "datasets.yaml"
    if not config.is_file():
        print(
            f"descloc summary: no configuration at {config}: --root must be the repository "
            "root (the folder with Snakefile and config/)",
            file=sys.stderr,
        )
        return 2
    try:
        with open(config) as f:
            cfg = load_config(yaml.safe_load(f), base_dir=root, source=str(config))
    except (InputError, yaml.YAMLError) as err:
        print(f"descloc summary: {err}", file=sys.stderr)
        return 2
    # names given by hand must be datasets; a snakemake command line's may be another
    # configfile's datasets, not built yet (a dry run), and snakemake has checked them
    given = list(names or []) if targets is None else []
    if targets is not None:
        names = datasets_of_targets(targets, cfg)
    names = names or list(cfg.raw["targets"])
    unknown = [_unknown_dataset(n, root, cfg, config) for n in given]
    for line in filter(None, unknown):
        print(f"descloc summary: {line}", file=sys.stderr)
    if any(unknown):
        return 2
    status = 0
    for name in names:
        try:
            _summarise(name, DatasetPaths(name, base=root))
        except InputError as err:  # a malformed result file: one line naming it
            print(f"descloc summary: {name}: {_one_line(err)}", file=sys.stderr)
            status = 2
    report = root / "results" / "report.html"
    if report.is_file():
        print(f"report: {report}")
    return status


def _unknown_dataset(name: str, root: Path, cfg: Any, config: Path) -> str | None:
    """Why ``name`` is no dataset (neither configured nor a folder of results/), with the
    closest names of those; None if it is one."""
    results = root / "results"
    if name in cfg.raw["datasets"] or (
        re.fullmatch(r"[a-z][a-z0-9_]*", name) and (results / name).is_dir()
    ):
        return None
    found = sorted(p.name for p in results.iterdir() if p.is_dir()) if results.is_dir() else []
    known = list(dict.fromkeys([*cfg.raw["datasets"], *(f for f in found if f != "paper")]))
    close = difflib.get_close_matches(name, known, n=3)
    hint = (
        "did you mean " + " or ".join(repr(c) for c in close) + "?"
        if close
        else f"configured: {', '.join(cfg.raw['datasets'])}"
    )
    return f"no dataset {name!r} (not in {config}, no results/{name}/); {hint}"


def _summarise(name: str, d: DatasetPaths) -> None:
    """Print dataset ``name``'s lines; InputError naming the first malformed result file."""
    meta = d.meta
    if not meta.is_file():
        print(f"{name}: no results yet (expected {meta})")
        return
    info = _json(meta)
    with _reading(meta):
        counts, unit = info["counts"], units_of(info)
        print(
            f"{name}: normalised dataset at {meta.parent} "
            f"({counts['train']} train, {counts['query']} query images; positions in {unit})"
        )
    if d.alignment.is_file():
        a = _json(d.alignment)
        with _reading(d.alignment):
            line = f"{name}: sparse model at {d.model} "
            line += f"({a['registered']}/{a['images']} registered"
            if a["aligned"]:
                median = amount(a["train"]["position_median"], unit)
                line += f"; aligned, train centres {median} median"
            print(line + ")")
    if d.scan_alignment.is_file():
        a = _json(d.scan_alignment)
        with _reading(d.scan_alignment):
            print(
                f"{name}: registered to the scan, model at {d.scan_model} (scale "
                f"{a['scale']:.6g}, fitness {a['fitness']:.3f}, inlier RMSE "
                f"{amount(a['inlier_rmse'], unit)}, overlap {a['overlap']:.3f})"
            )
    if d.map_report.is_file():
        m = _json(d.map_report)
        with _reading(d.map_report):
            spacing = m.get("median_spacing")
            extra = "" if spacing is None else f", median spacing {amount(spacing, unit)}"
            print(f"{name}: map at {d.map} ({int(m['points'])} points{extra})")
    if d.table.is_file():
        path = d.table_all if d.table_all.is_file() else d.table
        table = _table(path)
        with _reading(path):
            lines = method_lines(table, d.poses)
        print(f"{name}: the paper's table at {d.table} (all methods: {d.table_all})")
        for line in lines:
            print(f"{name}:   {line}")
    plots = d.top_view_plot.parent
    if plots.is_dir():
        print(f"{name}: figures in {plots}")


#: Target rules of the Snakefile that name no dataset in their words, and what they build.
_TARGET_RULES = ("all", "all_datasets", "all_tables", "all_offline_tables", "all_ingested")


def datasets_of_targets(words: list[str], cfg: Any) -> list[str]:
    """The datasets that the snakemake command line ``words`` builds, in order, once each:
    a path ``results/<dataset>/...``, a paper table ``results/paper/table<n>.*`` (its
    dataset), or a target rule of the Snakefile; no target at all is the default target (the
    config's ``targets``). Options and their values are ignored."""
    from descloc.evaluation.paper_numbers import OFFLINE_DATASETS, PAPER_DATASETS, PAPER_TABLE8

    paper = [d for d in PAPER_DATASETS if d in cfg.raw["paper_datasets"]]
    rules = {
        "all": list(cfg.raw["targets"]),
        "all_datasets": list(cfg.raw["datasets"]),
        "all_ingested": list(cfg.raw["datasets"]),
        "all_tables": paper,
        "all_offline_tables": list(OFFLINE_DATASETS),
    }
    out: list[str] = []
    targets = False
    for word in words:
        m = re.fullmatch(r"(?:\./)?results/paper/table(\d)\.\w+", word)
        if m and 1 <= int(m.group(1)) <= 8:
            targets = True
            n = int(m.group(1))
            out += (
                [d for d in PAPER_TABLE8["datasets"] if d in paper]
                if n == 8
                else [PAPER_DATASETS[n - 1]]
            )
        elif m := re.fullmatch(r"(?:\./)?results/([a-z][a-z0-9_]*)/.*", word):
            targets = True
            if m.group(1) != "paper":
                out.append(m.group(1))
        elif word in rules:
            targets = True
            out += rules[word]
    if not targets:
        out = rules["all"]
    return list(dict.fromkeys(out))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="descloc")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser(
        "summary", help="print where the default target's results are, with numbers and units"
    )
    p.add_argument("--root", type=Path, default=Path.cwd(), help="repository root")
    p.add_argument("datasets", nargs="*", help="datasets (default: the config's targets)")
    p.add_argument(
        "--targets",
        nargs=argparse.REMAINDER,
        help="the rest is a snakemake command line: summarise the datasets its targets build",
    )
    cli_localize.add_parser(sub)
    args = parser.parse_args(argv)
    if args.command == "summary":
        return summary(args.root, args.datasets, targets=args.targets)
    if args.command == "localize":
        import logging

        level = logging.INFO if args.verbose else logging.WARNING
        logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
        try:
            return cli_localize.run(args)
        except InputError as err:  # a known input problem: one line naming it
            print(f"descloc localize: {err}", file=sys.stderr)
            return 2
    return 2


if __name__ == "__main__":
    sys.exit(main())
