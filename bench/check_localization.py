"""Check: localization results of a dataset against its ground truth, per method: registered
count, false registrations (registered but more than --max-position m or --max-rotation deg
off), median errors, and the median per-query time with its split (details.csv).

    .venv/bin/python bench/check_localization.py --dataset herzjesu25
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from descloc.data import images_in, read_gt_poses, read_meta, read_split, units_of
from descloc.evaluation.metrics import localization_errors, position_error_column
from descloc.localization import methods
from descloc.paths import DatasetPaths

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", default="synthetic")
    ap.add_argument("--max-position", type=float, default=1.0)
    ap.add_argument("--max-rotation", type=float, default=10.0)
    args = ap.parse_args()
    d = DatasetPaths(args.dataset, base=REPO)
    queries = images_in(read_split(d.split), "query")
    gt = read_gt_poses(d.gt_poses)
    unit = units_of(read_meta(d.meta))
    column = position_error_column(unit)
    for method in methods.names():
        path = d.details(method)
        if not path.is_file():
            print(f"{method}: no {path}")
            continue
        details = pd.read_csv(path)
        err = localization_errors(details, gt, method=method, queries=queries, unit=unit)
        reg = err[err.registered]
        false = reg[
            (reg[column] > args.max_position) | (reg.rotation_error_deg > args.max_rotation)
        ]
        times = {c[8:]: details[c].median() for c in details.columns if c.startswith("seconds_")}
        print(
            f"{args.dataset} {method}: {len(reg)}/{len(err)} registered, {len(false)} false; "
            f"median {reg[column].median():.4f} {unit} / "
            f"{reg.rotation_error_deg.median():.3f} deg; "
            f"median {details.seconds.median():.2f} s per query "
            + "("
            + ", ".join(f"{k} {v:.2f}" for k, v in times.items())
            + ")"
        )
        for r in err.rename(columns={column: "position"}).itertuples():
            d = details[details.image == r.image]
            why = "" if r.registered else f"  [{d.reason.iloc[0] if len(d) else 'missing'}]"
            print(
                f"    {r.image}: {r.position:.4f} {unit} {r.rotation_error_deg:.3f} deg, "
                f"{int(d.inliers.iloc[0]) if len(d) else 0} inliers{why}"
            )


if __name__ == "__main__":
    main()
