"""Benchmark: per-query localization time, split into SIFT extraction, shortlist, forest
scoring and pose estimation, for the Descriptor-Matcher and the SfM baseline, on the queries
of a dataset whose workflow outputs exist (matcher.joblib, features3d, baseline_index.npz).

Each query is localized --repeats times per method, the methods in turn within each repeat (so
that both see the same machine state); the medians over repeats and queries are printed, and
each method's ratio to the SfM baseline (a query's time starts after its image is read; the
read is shown apart). Baselines in the same run: scikit-learn's predict_proba on one query's
shortlist pairs against the compiled forest the localizer uses (ratio printed), and exhaustive
scoring: the compiled forest scores every (2D, 3D) pair of --exhaustive-features query features
(all 3D keypoints each), and the per-pair time gives the exhaustive cost of a whole query at
equal forest settings; the ratio shortlist / exhaustive is printed. Not a test: these machines
are shared and noisy.

Each method's median position and rotation errors against the dataset's ground truth are
printed beside its time (first repeat), so that a faster setting can be seen to keep accuracy.
``--candidate KEY=VALUE[,KEY=VALUE...]`` (repeatable; keys of the config section ``localize``,
dotted for ``pose.*``) adds a method: the Descriptor-Matcher with those settings, same run
(``sift_first_octave`` included: each method extracts its query SIFT with its own settings).

    .venv/bin/python bench/bench_localize.py --dataset herzjesu25 --repeats 3
    .venv/bin/python bench/bench_localize.py --dataset synthetic --candidate pair_budget=100000
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
from pathlib import Path

import _outputs
import numpy as np
import pandas as pd
import yaml
from _outputs import load_outputs

from descloc.data import read_gt_poses
from descloc.evaluation.metrics import localization_errors, position_error_column
from descloc.localization import methods
from descloc.localization.localizers import (
    DescriptorMatcherLocalizer,
    localize_options,
    localize_queries,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", default="herzjesu25")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--exhaustive-features", type=int, default=300)
    ap.add_argument(
        "--directory",
        type=Path,
        default=_outputs.REPO,
        help="the workflow directory whose results/ are read (default: this checkout)",
    )
    ap.add_argument(
        "--candidate",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="localize settings of an extra Descriptor-Matcher (repeatable)",
    )
    ap.add_argument(
        "--skip-forest-checks",
        action="store_true",
        help="only the per-query times (no scikit-learn or exhaustive comparison)",
    )
    args = ap.parse_args()
    out = load_outputs(args.dataset, threads=args.threads, base=args.directory)
    res, queries, cams, opts, f = out.paths, out.queries, out.cameras, out.options, out.features
    # every localizer of the registry, built as its chunk jobs build it, each with its own
    # LocalizeOptions: the query SIFT is the sparse stage's for the baseline, and may start at a
    # later octave for a Descriptor-Matcher (sift_first_octave)
    options, localizers = {}, {}
    for name in methods.localizers():
        job = methods.job_options(name, out.params, dataset=args.dataset, seed=out.seed)
        files = methods.job_inputs(name, res, out.params)
        built = methods.get(name).build(files, job, args.threads)
        localizers[name], options[name] = built.localizer, built.options
    matcher = localizers[methods.PAPER].matcher  # loaded once, by the registry's build
    matcher.forest.n_jobs = args.threads  # the scikit-learn baseline below
    for spec in args.candidate:  # one extra Descriptor-Matcher per --candidate
        params = copy.deepcopy(out.params)
        for item in spec.split(","):
            key, sep, value = item.partition("=")
            if not sep:
                raise SystemExit(f"bench_localize: --candidate {item!r} is not KEY=VALUE")
            *parents, leaf = key.split(".")
            section = params["localize"]
            for k in parents:
                section = section[k]
            if leaf not in section:
                raise SystemExit(f"bench_localize: localize has no setting {key!r}")
            section[leaf] = yaml.safe_load(value)
        cand_opts = localize_options(params, threads=args.threads, seed=out.seed)
        localizers[f"{methods.PAPER}[{spec}]"] = DescriptorMatcherLocalizer(
            matcher, f.points3D, f.descriptors, cand_opts
        )
        options[f"{methods.PAPER}[{spec}]"] = cand_opts
    gt = read_gt_poses(res.gt_poses)
    print(f"{args.dataset}: {len(queries)} queries x {args.repeats} repeats, "
          f"{len(f)} 3D keypoints, {args.threads} threads")  # fmt: skip
    rows: dict[str, list[dict]] = {m: [] for m in localizers}
    first: dict[str, list[dict]] = {m: [] for m in localizers}
    for _ in range(args.repeats):  # interleaved: each repeat runs every method in turn
        for method, loc in localizers.items():
            results = localize_queries(loc, image_dir=out.images, names=queries, cameras=cams,
                                       model=None, options=options[method])  # fmt: skip
            rows[method] += [{"total": r.seconds, **r.timing, "registered": r.registered,
                              "pairs_scored": r.pairs_scored} for r in results]  # fmt: skip
            first[method] = first[method] or [r.row() for r in results]
    totals = {}
    for method in localizers:
        err = localization_errors(pd.DataFrame(first[method]), gt, method=method,
                                  queries=queries, unit=out.unit)  # fmt: skip
        err = err[err.registered]
        keys = [k for k in rows[method][0] if k not in ("registered", "pairs_scored")]
        med = {k: statistics.median(r[k] for r in rows[method]) for k in keys}
        totals[method] = med["total"]
        reg = sum(r["registered"] for r in rows[method]) / args.repeats
        print(f"  {method:20s} median per query {med['total']:.2f} s = "
              + ", ".join(f"{k} {v:.2f}" for k, v in med.items() if k != "total")
              + f"; registered {reg:.0f}/{len(queries)}"
              + (f"; median error {err[position_error_column(out.unit)].median():.4g} "
                 f"{out.unit}, "
                 f"{err.rotation_error_deg.median():.3g} deg" if len(err) else ""))  # fmt: skip
        if method == methods.PAPER:
            pairs = statistics.median(r["pairs_scored"] for r in rows[method])
            per_pair = med["forest"] / max(pairs, 1)
    base = methods.BASELINE
    for method, total in totals.items():
        if method != base:
            print(f"  {method} / {base} median per query: {total / totals[base]:.3f}")
    if args.skip_forest_checks:
        return
    # one query's shortlist pairs: the compiled forest against scikit-learn's predict_proba
    from descloc.localization.localizers import candidates_per_feature
    from descloc.sfm.sift import SiftExtractor

    sift = SiftExtractor(opts.sift)
    feats = sift.extract(sift.read(out.images / queries[0]))
    # the keypoints queries are matched against (the shortlist's indices refer to these)
    searched = f.descriptors if matcher.searched is None else f.descriptors[matcher.searched]
    length = candidates_per_feature(opts, len(feats), len(searched))
    cand = matcher.shortlist.candidates(feats.descriptors, length)
    t_cf, t_sk = [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        got = matcher.score_candidates(searched, feats.descriptors, cand, threads=args.threads)
        t_cf.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        want = np.empty(cand.size, np.float32)
        flat = cand.reshape(-1)
        for a in range(0, flat.size, 65_536):  # row chunks, as the scoring did before
            i = np.arange(a, min(a + 65_536, flat.size))
            want[i] = matcher.score(searched[flat[i]], feats.descriptors[i // length])
        t_sk.append(time.perf_counter() - t0)
    cf, sk = statistics.median(t_cf), statistics.median(t_sk)
    print(f"  forest on {cand.size} pairs ({queries[0]}): compiled {cf:.2f} s, scikit-learn "
          f"{sk:.2f} s, ratio {cf / sk:.3f}; max |difference| "
          f"{np.abs(got.reshape(-1) - want).max():.1e}")  # fmt: skip
    # exhaustive scoring at equal forest settings (the compiled forest), on a subset of features
    d2 = feats.descriptors[: args.exhaustive_features]
    every = np.broadcast_to(np.arange(len(searched)), (len(d2), len(searched)))
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        matcher.score_candidates(searched, d2, every, threads=args.threads)
        times.append(time.perf_counter() - t0)
    ex_pair = statistics.median(times) / (len(d2) * len(searched))
    ex_query = ex_pair * len(feats) * len(searched)
    print(f"  exhaustive scoring: {1e6 * ex_pair:.3f} us/pair -> {ex_query:.0f} s for one query "
          f"({len(feats)} features x {len(searched)} keypoints, from {len(d2)} features); "
          f"shortlist forest {per_pair * pairs:.2f} s, ratio shortlist/exhaustive "
          f"{per_pair * pairs / ex_query:.4f}")  # fmt: skip


if __name__ == "__main__":
    main()
