"""Benchmark of the CPU stereo backend (:func:`descloc.mvs.run_cpu_stereo`).

Not a test. For each image size it renders a synthetic street corner (12 train views), builds
the exact sparse model from the ground truth (no SfM), undistorts it into a COLMAP workspace,
then times ``run_cpu_stereo`` (photometric maps + geometric filter, files written) on a fixed
subset of reference images, ``--repeats`` times, and reports the median wall-clock and CPU
seconds per image, for

- ``full``: the default :class:`CpuStereoOptions`;
- ``baseline``: the same code reduced to a plain fronto-parallel plane sweep with ONE source
  view (``num_source_images=1, max_plane_directions=0, patch_match_iterations=0,
  normal_window_radius=0``): coarse sweep, one full-resolution NCC evaluation, filters.

``ratio`` = full / baseline, measured in the same run. Timings are wall-clock on whatever else
runs on the machine (the load average is printed); CPU seconds are the process's.

    .venv/bin/python bench/bench_stereo.py [--sizes 640x480,1200x900] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import statistics
import sys
import tempfile
import time
import zlib  # noqa: F401  (before pycolmap: see descloc/__init__.py)
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("TQDM_DISABLE", "1")  # before tqdm is imported: no per-image bars

import pycolmap  # noqa: E402

from descloc.mvs.cpu_stereo import run_cpu_stereo  # noqa: E402
from descloc.mvs.options import CpuStereoOptions  # noqa: E402
from descloc.synthetic.scene import SceneOptions, generate_scene  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the test scenes
from fixtures.mvs_scene import ground_truth_model  # noqa: E402

BASE_FOCAL = 525.0  # at 640 px width


def _workspace(root: Path, width: int, height: int, n_train: int) -> Path:
    scene = root / f"scene_{width}x{height}"
    if not (scene / "scene.json").is_file():
        generate_scene(
            scene,
            SceneOptions(
                n_train=n_train,
                n_query=0,
                width=width,
                height=height,
                focal=BASE_FOCAL * width / 640.0,
                scanner_points=200_000,
            ),
        )
    ws = root / f"dense_{width}x{height}"
    if not (ws / "sparse").is_dir():
        ground_truth_model(scene, root / f"sparse_{width}x{height}", num_points=20_000)
        pycolmap.undistort_images(
            output_path=str(ws),
            input_path=str(root / f"sparse_{width}x{height}"),
            image_path=str(scene / "images"),
            undistort_options=pycolmap.UndistortCameraOptions(max_image_size=max(width, height)),
        )
    return ws


def _time(
    ws: Path, options: CpuStereoOptions, names: list[str], repeats: int
) -> tuple[float, float]:
    walls, cpus = [], []
    for _ in range(repeats):
        shutil.rmtree(ws / "stereo" / "depth_maps", ignore_errors=True)
        shutil.rmtree(ws / "stereo" / "normal_maps", ignore_errors=True)
        t0, c0 = time.perf_counter(), time.process_time()
        run_cpu_stereo(ws, options, image_names=names)
        walls.append((time.perf_counter() - t0) / len(names))
        cpus.append((time.process_time() - c0) / len(names))
    return statistics.median(walls), statistics.median(cpus)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="640x480,1200x900")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--images", type=int, default=4, help="reference images timed")
    parser.add_argument("--n-train", type=int, default=12, help="views in the scene")
    parser.add_argument("--work-dir", type=Path, default=None, help="reused between runs")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)

    root = args.work_dir or Path(tempfile.mkdtemp(prefix="bench_stereo_"))
    root.mkdir(parents=True, exist_ok=True)
    full = CpuStereoOptions()
    baseline = replace(
        full,
        num_source_images=1,
        max_plane_directions=0,
        patch_match_iterations=0,
        normal_window_radius=0,
    )
    results = []
    for size in args.sizes.split(","):
        width, height = (int(v) for v in size.lower().split("x"))
        ws = _workspace(root, width, height, args.n_train)
        rec = pycolmap.Reconstruction(str(ws / "sparse"))
        all_names = sorted(rec.image(i).name for i in rec.reg_image_ids())
        mid = len(all_names) // 2 - args.images // 2
        names = all_names[mid : mid + args.images]  # middle of the path: full source sets
        load = os.getloadavg()[0]
        full_wall, full_cpu = _time(ws, full, names, args.repeats)
        base_wall, base_cpu = _time(ws, baseline, names, args.repeats)
        row = {
            "size": f"{width}x{height}",
            "images": len(names),
            "repeats": args.repeats,
            "full_s_per_image": full_wall,
            "full_cpu_s_per_image": full_cpu,
            "baseline_s_per_image": base_wall,
            "baseline_cpu_s_per_image": base_cpu,
            "ratio": full_wall / base_wall,
            "load_average": load,
        }
        results.append(row)
        print(
            f"{row['size']:>10}: full {full_wall:6.2f} s/image (cpu {full_cpu:6.2f}), "
            f"baseline {base_wall:6.2f} s/image (cpu {base_cpu:6.2f}), "
            f"ratio {row['ratio']:.2f}, load {load:.1f}",
            flush=True,
        )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    if args.work_dir is None:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
