"""The focal length estimated with the pose (``cli localize --estimate-focal``) on synthetic
queries with their focal length withheld: per inlier share, the median focal error, position
and rotation error, the share registered and the time per query.

    python bench/bench_estimate_focal.py --queries 40 --ratios 0.05 0.1 0.2

The queries are tests/localization/test_estimate_focal.py's: a 640x480 camera with a field of
view drawn from 30-100 degrees, 800 matches of which the given share is right (1 px noise), the
others a wrong 3D point, scores higher for the right ones on average; the search starts at
COLMAP's guess 1.2 * max(width, height) (45 degrees)."""

from __future__ import annotations

import argparse
import importlib.util
import time
from pathlib import Path

import numpy as np

from descloc.localization.intrinsics import default_camera, estimate_focal_pose
from descloc.localization.robust import PoseOptions

TEST = Path(__file__).resolve().parents[1] / "tests" / "localization" / "test_estimate_focal.py"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--queries", type=int, default=40)
    ap.add_argument("--ratios", type=float, nargs="+", default=[0.05, 0.1, 0.2])
    args = ap.parse_args()
    spec = importlib.util.spec_from_file_location("queries", TEST)
    assert spec is not None and spec.loader is not None
    queries = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(queries)
    for ratio in args.ratios:
        rng = np.random.default_rng(1)
        found, seconds, registered = [], [], 0
        for seed in range(args.queries):
            q = queries.synthetic_query(seed, fov_deg=rng.uniform(30, 100), inlier_ratio=ratio)
            t0 = time.perf_counter()
            res, camera = estimate_focal_pose(
                q["uv"], q["X"], default_camera(*q["size"]), scores=q["scores"],
                options=PoseOptions(inlier_threshold_px=4.0, seed=seed),
            )  # fmt: skip
            seconds.append(time.perf_counter() - t0)
            if res.registered and camera is not None:
                registered += 1
                R, t = res.cam_from_world_R, res.cam_from_world_t
                found.append(queries.errors(q, R, t, camera.params[0]))
        err = np.array(found).reshape(-1, 3)
        med = np.median(err, axis=0) if len(err) else [np.nan] * 3
        worst = err[:, 0].max() if len(err) else np.nan
        print(
            f"inlier share {ratio:g}: {registered}/{args.queries} registered; median focal error "
            f"{100 * med[0]:.3f} % (largest {100 * worst:.2f} %), position {med[1]:.4f}, "
            f"rotation {med[2]:.3f} deg; median {np.median(seconds):.2f} s per query",
            flush=True,
        )


if __name__ == "__main__":
    main()
