"""Check: the Descriptor-Matcher's accuracy and time against ``localize.pair_budget`` (pairs
the forest scores per query), on a dataset whose workflow outputs exist (matcher.joblib,
features3d). Each budget localizes every query once with the dataset's other settings and
prints registered / false registrations (more than 1 m or 10 deg off), median errors against
the ground truth, the inlier counts and the median time split. Not a test: times are noisy.

    .venv/bin/python bench/sweep_pair_budget.py --dataset herzjesu25 --budgets 800000 500000 300000
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

import pandas as pd
from _outputs import REPO, load_outputs

from descloc.data import read_gt_poses
from descloc.evaluation.metrics import localization_errors, position_error_column
from descloc.localization import methods
from descloc.localization.localizers import DescriptorMatcherLocalizer, localize_queries
from descloc.localization.results import write_results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", default="herzjesu25")
    ap.add_argument("--budgets", type=int, nargs="+", default=[800_000, 500_000, 300_000])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--directory", type=Path, default=None,
                    help="the workflow's directory (default this checkout)")  # fmt: skip
    ap.add_argument("--configfile", type=Path, nargs="*", default=[],
                    help="config over config/datasets.yaml that defines --dataset")  # fmt: skip
    ap.add_argument("--shares", type=float, nargs="*", default=[None],
                    help="localize.min_shortlist_share values, each with every budget")  # fmt: skip
    args = ap.parse_args()
    out = load_outputs(args.dataset, threads=args.threads, base=args.directory or REPO,
                       configfiles=args.configfile)  # fmt: skip
    queries, f = out.queries, out.features
    gt = read_gt_poses(out.paths.gt_poses)
    for share, budget in [(s, b) for s in args.shares for b in args.budgets]:
        o = replace(out.options, pair_budget=budget, min_shortlist_share=share)
        loc = DescriptorMatcherLocalizer(out.matcher, f.points3D, f.descriptors, o)
        results = localize_queries(loc, image_dir=out.images, names=queries, cameras=out.cameras,
                                   model=None, options=o)  # fmt: skip
        with tempfile.TemporaryDirectory() as tmp:
            details = pd.read_csv(write_results(Path(tmp) / "details.csv", results))
        err = localization_errors(details, gt, method=methods.PAPER, queries=queries,
                                  unit=out.unit)  # fmt: skip
        reg = err[err.registered]
        position = reg[position_error_column(out.unit)]
        false = int(((position > 1) | (reg.rotation_error_deg > 10)).sum())
        times = {c[8:]: details[c].median() for c in details.columns if c.startswith("seconds_")}
        print(f"{args.dataset} pair_budget {budget}, share {share}: {len(reg)}/{len(err)} "
              f"registered, {false} "
              f"false; median {position.median():.4f} {out.unit} / "
              f"{reg.rotation_error_deg.median():.3f} deg; inliers {details.inliers.tolist()}; "
              f"median {details.seconds.median():.2f} s ("
              + ", ".join(f"{k} {v:.2f}" for k, v in times.items())
              + ")", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
