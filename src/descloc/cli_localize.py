"""``python -m descloc.cli localize``: new photos localized against a dataset's trained map,
outside the workflow's DAG, by the workflow's own localizers with the dataset's own settings.

The trained files are the workflow's (:class:`descloc.paths.DatasetPaths`): the matcher and
the 3D features it was trained on (Descriptor-Matcher), the baseline index (SfM baseline),
the coloured dense map (refinement, figures). The configuration is read as Snakemake reads
it (``config/datasets.yaml``, then each ``--configfile`` over it), so the SIFT, localization,
refinement settings and the seed are the rule's: a dataset's own query photo gets the pose
the workflow's ``localize`` rule gives it.

A photo's intrinsics, in this order: ``--camera``; the dataset's camera where the photo is
one of the dataset's images (the same name below ``dataset/images`` and the same bytes: the
rule's :func:`~descloc.localization.localizers.query_camera`); its EXIF focal length
(:mod:`descloc.localization.intrinsics`); ``--default-focal-factor``; else the photo is
reported unregistered with the reason "no intrinsics". With ``--estimate-focal`` a photo
without a usable focal length has it estimated together with its pose (from
``--default-focal-factor``'s guess, or COLMAP's 1.2: :func:`~descloc.localization.intrinsics.
estimate_focal_pose`; the Descriptor-Matcher and its refinement). Every camera is checked
(:func:`~descloc.localization.intrinsics.check_camera`, the dataset's ``ingest.min_fov_deg``
and ``max_fov_deg``): ``--camera`` or ``--default-focal-factor`` that no photo can have ends
the command before anything is loaded; so does an impossible EXIF focal length unless
``--default-focal-factor`` or ``--estimate-focal`` stands in for it.

Writes ``poses.csv`` (the workflow's poses.csv columns, with the camera centre ``cx, cy,
cz``, in the user's frame: the map's plus the dataset's ``frame_offset``), ``details.csv``
(also the timing split, the Descriptor-Matcher's count of pairs scored, the reason a photo
is not registered, the photo's path and where its intrinsics came from) and, with
``--figure``, one PNG per photo (two photos that would write one figure are refused). Every
photo is decoded whole first. A missing trained file, an unreadable or truncated photo, a
photo name with a control character, ``--out`` naming a file: each ends the command with
one line naming it (exit status 2) before any photo is localized; anything
else that goes wrong is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import textwrap
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from descloc.cli_photos import Photo, collect_photos, resolve_intrinsics
from descloc.errors import InputError, MissingInputError
from descloc.localization import methods
from descloc.localization.intrinsics import (
    DEFAULT_FOCAL_FACTOR,
    FovBounds,
    Intrinsics,
    check_camera,
    field_of_view_deg,
    image_size,
    parse_camera,
)
from descloc.localization.results import POSE_COLUMNS, QueryResult
from descloc.paths import DatasetPaths
from descloc.utils.logs import libraries_to

logger = logging.getLogger(__name__)
LIBRARY_LOG = "localize.log"  # below --out: what COLMAP prints (its glog lines)


def _camera_arg(text: str) -> Any:
    try:
        return parse_camera(text)
    except InputError as err:  # argparse shows an ArgumentTypeError's own message
        raise argparse.ArgumentTypeError(str(err)) from None


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """The ``localize`` subcommand's parser, added to ``sub`` (argparse subparsers)."""
    p = sub.add_parser(
        "localize",
        help="localize new photos against a dataset's trained map",
        description=(
            "Localize photos against the trained map of DATASET (the workflow's files under "
            "results/DATASET/), with the dataset's configured settings. Intrinsics: --camera, "
            "else the dataset's camera for one of its own images, else EXIF, else "
            "--default-focal-factor, else the photo is reported as having none."
        ),
    )
    p.add_argument(
        "photos", nargs="+", type=Path, help="photos, or folders of photos (searched recursively)"
    )
    p.add_argument("--dataset", required=True, help="the trained dataset (config name)")
    p.add_argument(
        "--method",
        choices=methods.names(),
        default=methods.PAPER,
        help=f"localization method (default: {methods.PAPER}, the paper's method)",
    )
    p.add_argument(
        "--root",
        type=Path,
        default=Path.cwd(),
        help="repository root, holding config/ and results/ (default: .)",
    )
    p.add_argument(
        "--configfile",
        type=Path,
        nargs="+",
        action="extend",
        default=[],
        metavar="YAML",
        help="configuration files over config/datasets.yaml, as snakemake takes them (e.g. "
        "--configfile config/ci.yaml my.yaml, or the option repeated), the later ones over the "
        "earlier; photos after it follow a --",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default: ROOT/results/DATASET/cli_localize/METHOD)",
    )
    p.add_argument(
        "--camera",
        type=_camera_arg,
        default=None,
        metavar="MODEL,W,H,PARAMS...",
        help="the intrinsics of every photo, as a COLMAP camera "
        "(e.g. SIMPLE_PINHOLE,640,480,520,320,240)",
    )
    p.add_argument(
        "--default-focal-factor",
        type=float,
        default=None,
        metavar="F",
        help=f"for a photo without other intrinsics: SIMPLE_PINHOLE with focal "
        f"length F * max(width, height) (COLMAP's guess is F = "
        f"{DEFAULT_FOCAL_FACTOR}; poses are only as good as the guess)",
    )
    p.add_argument(
        "--estimate-focal",
        action="store_true",
        help="for a photo without a usable focal length: estimate it together with the pose "
        "(from --default-focal-factor's guess, else 1.2; descriptor_matcher and its refinement)",
    )
    p.add_argument(
        "--figure",
        action="store_true",
        help="write one PNG per photo: the photo beside the map rendered from its pose",
    )
    p.add_argument(
        "--threads", type=int, default=os.cpu_count() or 1, help="threads (default: all cores)"
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log each step (INFO)")
    return p


def figure_files(names: Sequence[str]) -> list[str]:
    """The figure file (below ``figures/``) of each photo name: its path with '/' as '__'
    and the suffix .png; two photos that would write one file are an InputError."""
    files = [name.replace("/", "__").rsplit(".", 1)[0] + ".png" for name in names]
    seen: dict[str, str] = {}
    for name, file in zip(names, files, strict=True):
        if file in seen:
            raise InputError(
                f"{seen[file]} and {name} would both write the figure figures/{file}; "
                "localize them in separate runs or rename one"
            )
        seen[file] = name
    return files


def check_arguments(args: argparse.Namespace, bounds: FovBounds, out: Path) -> None:
    """What the command line alone can be refused for, before anything is read: ``--out`` a
    file, ``--camera`` or ``--default-focal-factor`` no photo camera has, ``--estimate-focal``
    with the SfM baseline."""
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} is a file, not a folder")
    if args.camera is not None:
        check_camera(args.camera, args.camera.width, args.camera.height, "--camera", bounds)
    factor = args.default_focal_factor
    if factor is not None:
        if not (math.isfinite(factor) and factor > 0):
            raise InputError(f"--default-focal-factor {factor:g}: must be a positive number")
        fov = field_of_view_deg(factor, 1)
        if not bounds.min_deg <= fov <= bounds.max_deg:
            raise InputError(
                f"--default-focal-factor {factor:g}: a field of view of {fov:.3g} deg across the "
                f"larger side, outside {bounds.min_deg:g}-{bounds.max_deg:g} deg (the dataset's "
                "ingest.min_fov_deg, max_fov_deg): no photo camera has it"
            )
    if args.estimate_focal and not methods.chain(args.method)[0].estimates_focal:
        able = [m for m in methods.names() if methods.chain(m)[0].estimates_focal]
        raise InputError(f"--estimate-focal works with {', '.join(able)} only")


def required_files(d: DatasetPaths, params: dict[str, Any], method: str, figure: bool) -> dict:
    """What ``method`` reads of the trained dataset (the files its chunk jobs read, and those
    of the method it refines), by what they are."""
    files = {"SfM model": d.model, "dataset description": d.meta}
    for m in methods.chain(method):
        files.update({m.what.get(k, k): path for k, path in m.files(d, params).items()})
    if figure:
        files["dense map"] = d.map
    return files


def _line(r: QueryResult) -> str:
    state = "registered" if r.registered else "NOT registered"
    text = f"{r.image}: {state}, {r.inliers} inliers / {r.matches} matches, {r.seconds:.2f} s"
    return text + (f" ({r.reason})" if r.reason and not r.registered else "")


def write_outputs(
    out: Path, results: list[QueryResult], photos: list[Photo], frame_offset: Any
) -> pd.DataFrame:
    """``out/poses.csv`` (the workflow's poses.csv columns, with the camera centre ``cx, cy,
    cz``) and ``out/details.csv`` (also
    :meth:`~descloc.localization.results.QueryResult.diagnostics`, the photo's path, its
    intrinsics' source and the (first) focal length used, NaN where none was, or where the
    estimate from ``--estimate-focal`` found none), in the user's frame: the map's local
    frame plus the dataset's ``frame_offset``
    (:func:`~descloc.localization.results.to_user_frame`)."""
    from descloc.localization.results import OUTPUT_COLUMNS, USER_FLOAT_FORMAT, to_user_frame
    from descloc.utils.io import write_csv

    rows = []
    for r, p in zip(results, photos, strict=True):
        row = r.row()
        row.update(r.diagnostics())
        cam = p.intrinsics.camera
        focal = float(cam.params[0]) if cam is not None and not p.estimate_focal else np.nan
        row.update({"path": str(p.path), "intrinsics": p.intrinsics.source, "focal_px": focal})
        rows.append(row)
    empty = [*POSE_COLUMNS, "reason", "path", "intrinsics", "focal_px"]
    frame = to_user_frame(pd.DataFrame(rows, columns=None if rows else empty), frame_offset)
    write_csv(out / "details.csv", frame, float_format=USER_FLOAT_FORMAT)
    write_csv(out / "poses.csv", frame[OUTPUT_COLUMNS], float_format=USER_FLOAT_FORMAT)
    return frame


def write_figures(
    out: Path, results: list[QueryResult], photos: list[Photo], map_path: Path, title: str
) -> list[Path]:
    """One PNG per photo in ``out``: the photo (with its inlier matches) beside the map
    rendered from its pose, or a blank panel with the reason it is not registered."""
    from PIL import Image

    from descloc.evaluation.query_figure import localization_figure, render_points
    from descloc.pointcloud.formats import read_point_cloud
    from descloc.utils.geometry import Pose

    cloud = read_point_cloud(map_path)
    colors = cloud.colors if cloud.colors is not None else np.full((len(cloud), 3), 90, np.uint8)
    written = []
    files = figure_files([r.image for r in results])
    for r, p, file in zip(results, photos, files, strict=True):
        with Image.open(p.path) as im:
            img = np.asarray(im.convert("RGB"))
        empty = np.zeros((0, 2))
        item: dict[str, Any] = {
            "name": r.image,
            "image": img,
            "points2D": empty,
            "projected": empty,
        }
        cam = p.intrinsics.camera
        if r.registered and cam is not None:
            camera = cam.to_pycolmap()
            pose = Pose(np.asarray(r.R), np.asarray(r.t))
            item["render"] = render_points(cloud.points, colors, pose, camera)
            item["caption"] = f"map rendered from the estimated pose ({r.inliers} inliers)"
            if r.inlier_points2D is not None and r.inlier_points3D is not None:
                pc = (pose.R @ np.asarray(r.inlier_points3D).T).T + pose.t
                item["points2D"] = np.asarray(r.inlier_points2D, dtype=np.float64)
                item["projected"] = np.asarray(camera.img_from_cam(pc)).reshape(-1, 2)
        else:
            item["render"] = np.full_like(img, 255)
            item["caption"] = textwrap.fill(f"not registered: {r.reason}", 60)
        written.append(localization_figure([item], out / "figures" / file, title=title))
    return written


def _localize(
    method: str,
    photos: list[Photo],
    params: dict[str, Any],
    seed: int,
    d: DatasetPaths,
    out: Path,
    threads: int,
    bounds: FovBounds,
) -> dict[str, QueryResult]:
    """Localize the ``photos`` that have intrinsics by ``method`` (its localizer, then each
    refiner of its chain), printing a line per photo; their results by name. The photos whose
    focal length was estimated get the estimate as their intrinsics."""
    from descloc.localization import localizers as loc

    name = d.dataset
    t0 = time.perf_counter()
    first, *refiners = methods.chain(method)
    options = methods.job_options(first.name, params, dataset=name, seed=seed)
    built = first.build(methods.job_inputs(first.name, d, params), options, threads)
    localizer, opts = built.localizer, built.options
    opts.fov_bounds = bounds
    print(
        f"descloc localize: {name}, {method}: loaded in {time.perf_counter() - t0:.2f} s; "
        f"{len(photos)} photos",
        flush=True,
    )
    usable = [p for p in photos if p.intrinsics.camera is not None]
    cameras = {p.name: p.intrinsics.camera.to_pycolmap() for p in usable}  # type: ignore[union-attr]
    estimated = {p.name for p in usable if p.estimate_focal}
    found = getattr(localizer, "estimated_cameras", {})

    def line(r: QueryResult) -> str:
        if r.image in estimated and r.image in found:
            return f"{_line(r)}; focal length estimated: f = {found[r.image].params[0]:.1f} px"
        return _line(r)

    report = None if refiners else (lambda r: print(line(r), flush=True))
    done = loc.localize_files(
        localizer,
        [(p.name, p.path) for p in usable],
        camera_of=cameras.__getitem__,
        options=opts,
        report=report,
        estimate_focal=estimated,
    )
    for p in usable:  # the estimated focal lengths: the figure's, the refinement's, the output's
        if p.estimate_focal and p.name in found:
            cam = found[p.name]
            cameras[p.name] = cam.to_pycolmap()
            p.intrinsics = Intrinsics(
                cam, p.intrinsics.source.replace("from f", f"f = {cam.params[0]:.1f} px, from f")
            )
            p.estimate_focal = False
        elif p.estimate_focal:
            p.intrinsics = Intrinsics(
                None, p.intrinsics.source.replace("estimated", "not estimated")
            )
    for refiner in refiners:
        done = _refine(refiner, done, usable, cameras, params, seed, d, out, threads)
    return {r.image: r for r in done}


def run(args: argparse.Namespace) -> int:
    """The ``localize`` command (see the module docstring); returns the exit status."""
    from descloc.config import load_config_files

    root = args.root
    base = root / "config" / "datasets.yaml"
    cfg = load_config_files([base, *args.configfile], base_dir=root)
    name, method = args.dataset, args.method
    params = cfg.params(name)  # a ConfigError names an unknown dataset
    d = DatasetPaths(name, base=root)
    if method not in methods.enabled(params):
        why = methods.get(method).disabled_hint or "the dataset's configuration switches it off"
        raise InputError(f"dataset {name!r} does not run {method}: {why}")
    bounds = FovBounds.of(params)
    out = args.out if args.out is not None else d.results / "cli_localize" / method
    check_arguments(args, bounds, out)
    listed = collect_photos(args.photos, d.images)
    if args.figure:
        figure_files([name for name, _ in listed])
    # every photo decoded whole: a bad one stops the command before anything is loaded
    sizes = {path: image_size(path) for _, path in listed}
    hint = f"snakemake --cores N -- {DatasetPaths(name).poses(method)}"
    for what, path in required_files(d, params, method, args.figure).items():
        if not path.exists():
            raise MissingInputError(
                f"no {what} of dataset {name!r} at {path}: train the map first ({hint})"
            )
    photos = resolve_intrinsics(
        listed,
        d,
        camera=args.camera,
        focal_factor=args.default_focal_factor,
        estimate_focal=args.estimate_focal,
        bounds=bounds,
        sizes=sizes,
    )
    threads = max(int(args.threads), 1)

    out.mkdir(parents=True, exist_ok=True)
    with libraries_to(out / LIBRARY_LOG):  # COLMAP's log lines: in the log, off the console
        by_name = _localize(method, photos, params, cfg.seed, d, out, threads, bounds)
    results = []
    for p in photos:
        if p.name in by_name:
            results.append(by_name[p.name])
        else:
            r = QueryResult(p.name, False, reason=p.intrinsics.source)
            print(_line(r), flush=True)
            results.append(r)
    from descloc.data import read_meta
    from descloc.utils.frame import offset_of

    write_outputs(out, results, photos, offset_of(read_meta(d.meta)))
    if args.figure:
        write_figures(out, results, photos, d.map, title=f"{name}: {method}")
    n = sum(r.registered for r in results)
    times = [r.seconds for r in results if r.image in by_name]
    per = f", {np.median(times):.2f} s per photo (median)" if times else ""
    print(f"descloc localize: {n}/{len(results)} registered{per}; poses in {out / 'poses.csv'} "
          f"(COLMAP's log: {out / LIBRARY_LOG})")  # fmt: skip
    return 0


def _refine(
    method: methods.Method,
    located: list[QueryResult],
    photos: list[Photo],
    cameras: dict[str, Any],
    params: dict[str, Any],
    seed: int,
    d: DatasetPaths,
    out: Path,
    threads: int,
) -> list[QueryResult]:
    """The results of the method that ``method`` refines, refined as rule refine_chunk
    refines a chunk: read back from the table the localizer writes (``out/<that
    method>.csv``), so that the refinement starts from the same (written) poses as the
    rule's."""
    from descloc.localization.results import LOCATED_COLUMNS, read_poses, write_results

    table = write_results(out / f"{method.refines}.csv", located)
    rows = read_poses(table, columns=LOCATED_COLUMNS)
    options = methods.job_options(method.name, params, dataset=d.dataset, seed=seed)
    refine = method.build(methods.job_inputs(method.name, d, params), options, threads)
    paths = {p.name: p.path for p in photos}
    features = {r.image: r.features for r in located if r.features is not None}
    results = refine(rows, image_of=paths.__getitem__, camera_of=cameras.__getitem__,
                     features_of=features.__getitem__)  # fmt: skip
    for r in results:
        print(_line(r), flush=True)
    return results


__all__ = [
    "add_parser",
    "check_arguments",
    "figure_files",
    "run",
    "write_outputs",
]
