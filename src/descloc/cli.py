"""Command-line helpers: ``python -m descloc.cli summary`` prints where the results are, with
their numbers and units;
``python -m descloc.cli localize`` localizes new photos against a trained map
(:mod:`descloc.cli_localize`)."""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

from descloc import cli_localize
from descloc.config import load_config
from descloc.datasets.base import units_of
from descloc.errors import InputError
from descloc.evaluation.metrics import TABLE_COLUMNS, round_significant
from descloc.paths import DatasetPaths
from descloc.steps.evaluate import MAIN_METHOD


def amount(value: float, unit: str) -> str:
    """``value`` to table.csv's significant figures, with its unit: "0.0458 m", "0.223 deg",
    "1.02 s" (a missing value: "n/a")."""
    return f"{round_significant(value):g} {unit}" if math.isfinite(value) else "n/a"


def _percentiles(row: pd.Series) -> str:
    """A table row's p25..p95 to table.csv's significant figures, then its unit."""
    return "/".join(f"{round_significant(row[c]):g}" for c in TABLE_COLUMNS[1:]) + f" {row.unit}"


def method_lines(table: pd.DataFrame, poses: Callable[[str], Path]) -> list[str]:
    """One line per method of a percentile table (``table_all.csv``, or a ``table.csv``,
    which has the Descriptor-Matcher's rows only), each number with its unit (the table's
    ``unit`` column: metres or model units for positions, degrees for rotations), and the
    median time per query from the method's ``poses(method)`` where it exists."""
    if "method" not in table.columns:  # a table.csv written before it named its method
        table = table.assign(method=MAIN_METHOD)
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
            seconds = pd.read_csv(path, usecols=["seconds"]).seconds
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
    if targets is not None:
        names = datasets_of_targets(targets, cfg)
    for name in names or cfg.raw["targets"]:
        d = DatasetPaths(name, base=root)
        meta = d.meta
        if not meta.is_file():
            print(f"{name}: no results yet (expected {meta})")
            continue
        info = json.loads(meta.read_text())
        counts, unit = info["counts"], units_of(info)
        print(
            f"{name}: normalised dataset at {meta.parent} "
            f"({counts['train']} train, {counts['query']} query images; positions in {unit})"
        )
        if d.alignment.is_file():
            a = json.loads(d.alignment.read_text())
            line = f"{name}: sparse model at {d.model} "
            line += f"({a['registered']}/{a['images']} registered"
            if a["aligned"]:
                median = amount(a["train"]["position_median"], unit)
                line += f"; aligned, train centres {median} median"
            print(line + ")")
        if d.scan_alignment.is_file():
            a = json.loads(d.scan_alignment.read_text())
            print(
                f"{name}: registered to the scan, model at {d.scan_model} (scale "
                f"{a['scale']:.6g}, fitness {a['fitness']:.3f}, inlier RMSE "
                f"{amount(a['inlier_rmse'], unit)}, overlap {a['overlap']:.3f})"
            )
        if d.map_report.is_file():
            m = json.loads(d.map_report.read_text())
            spacing = m.get("median_spacing")
            extra = "" if spacing is None else f", median spacing {amount(spacing, unit)}"
            print(f"{name}: map at {d.map} ({m['points']} points{extra})")
        if d.table.is_file():
            print(f"{name}: the paper's table at {d.table} (all methods: {d.table_all})")
            table = pd.read_csv(d.table_all if d.table_all.is_file() else d.table)
            for line in method_lines(table, d.poses):
                print(f"{name}:   {line}")
        plots = d.top_view_plot.parent
        if plots.is_dir():
            print(f"{name}: figures in {plots}")
    report = root / "results" / "report.html"
    if report.is_file():
        print(f"report: {report}")
    return 0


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
