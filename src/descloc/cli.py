"""Command-line helpers: ``python -m descloc.cli summary`` prints where the results are."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import yaml

from descloc.config import load_config


def summary(root: Path) -> int:
    """Print, per target dataset, the deepest result the workflow has written."""
    with open(root / "config" / "datasets.yaml") as f:
        cfg = load_config(yaml.safe_load(f), base_dir=root)
    for name in cfg.raw["targets"]:
        meta = root / "results" / name / "dataset" / "dataset.json"
        if meta.is_file():
            counts = json.loads(meta.read_text())["counts"]
            print(
                f"{name}: normalised dataset at {meta.parent} "
                f"({counts['train']} train, {counts['query']} query images)"
            )
        else:
            print(f"{name}: no results yet (expected {meta})")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="descloc")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("summary", help="print where the default target's results are")
    p.add_argument("--root", type=Path, default=Path.cwd(), help="repository root")
    args = parser.parse_args(argv)
    if args.command == "summary":
        return summary(args.root)
    return 2


if __name__ == "__main__":
    sys.exit(main())
