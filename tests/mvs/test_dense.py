"""The dense stage: the MVS workspace belongs to its inputs (rebuilt when the model, the
images, the mode or the image size change; depth maps cleared when the stereo options change;
a killed run resumes its own maps), and the map stage (query-only points removed, SOR, scanner
clouds), all on real COLMAP undistortion, CPU stereo and fusion of a tiny synthetic scene."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pycolmap
import pytest
from fixtures.mvs_scene import ground_truth_model

from descloc.errors import InputError
from descloc.mvs import read_array, read_visibility
from descloc.mvs.dense import (
    STEREO_STAMP,
    WORKSPACE_STAMP,
    DenseOptions,
    FusionOptions,
    MapOptions,
    build_map,
    reconstruct_dense,
    scanner_cloud,
)
from descloc.pointcloud.cloud import PointCloud, read_point_cloud, write_ply
from descloc.synthetic.scene import SceneOptions, generate_scene

# 6 train + 2 query views at 160x120: COLMAP's undistortion, our stereo and COLMAP's fusion
# in a few seconds per run
TINY = SceneOptions(
    n_train=6, n_query=2, scanner_points=60_000, width=160, height=120, focal=131.25
)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("tiny_dense")
    scene = generate_scene(root / "scene", TINY)
    # image ids in a random order: the fusion's image indices differ from the name order
    rec = ground_truth_model(scene, root / "model", num_points=8000, permute_ids=True)
    names = sorted(im.name for im in rec.images.values())
    train = {n for n in names if n.startswith("train/")}
    return {"scene": scene, "model": root / "model", "images": scene / "images", "train": train}


def _options(**kw) -> DenseOptions:
    # deterministic: COLMAP fuses on one thread (on two, the cloud differs from run to run)
    return DenseOptions(
        backend="cpu", deterministic=True, fusion=FusionOptions(min_num_pixels=3), **kw
    )


def _run(tiny: dict, out: Path, **kw) -> dict:
    return reconstruct_dense(
        model_dir=kw.pop("model", tiny["model"]),
        image_dir=kw.pop("images", tiny["images"]),
        train=tiny["train"],
        workspace=out / "workspace",
        fused=out / "fused.ply",
        options=_options(**kw),
    )


def _workspace_images(ws: Path) -> list[str]:
    rec = pycolmap.Reconstruction(str(ws / "sparse"))
    return sorted(im.name for im in rec.images.values())


def _maps(ws: Path, kind: str) -> dict[str, float]:
    """mtime (ns) of every ``kind`` depth map in the workspace, by file name."""
    d = ws / "stereo" / "depth_maps"
    return {p.name: p.stat().st_mtime_ns for p in sorted(d.glob(f"*.{kind}.bin"))}


def _assert_same_cloud(a: Path, b: Path) -> None:
    pa, pb = read_point_cloud(a).points, read_point_cloud(b).points
    assert pa.shape == pb.shape
    np.testing.assert_allclose(pa, pb, atol=1e-6)


@pytest.fixture(scope="module")
def paper_run(tiny: dict, tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("paper_run")
    report = _run(tiny, out)
    return {"out": out, "report": report}


def test_strict_after_paper_rebuilds_the_workspace_from_train_images(
    tiny: dict, paper_run: dict
) -> None:
    """The bug: the workspace of a paper-mode run (all images) was reused in strict mode."""
    out, first = paper_run["out"], paper_run["report"]
    ws = out / "workspace"
    assert first["workspace"] == "built" and first["images"] == 8
    assert len(_workspace_images(ws)) == 8
    strict_out = out.parent / "strict"
    shutil.copytree(out, strict_out)  # the same workspace, as a later run would find it
    report = _run(tiny, strict_out, mode="strict")
    assert report["workspace"] == "built" and report["mode"] == "strict"
    assert _workspace_images(strict_out / "workspace") == sorted(tiny["train"])
    assert report["images"] == 6
    order = (strict_out / "fused.ply.images.txt").read_text().split()
    assert sorted(order) == sorted(tiny["train"])  # no query image made any point
    stamp = json.loads((strict_out / "workspace" / WORKSPACE_STAMP).read_text())
    assert stamp["mode"] == "strict"


def test_new_image_size_rebuilds_the_workspace(tiny: dict, paper_run: dict) -> None:
    out = paper_run["out"].parent / "smaller"
    shutil.copytree(paper_run["out"], out)
    report = _run(tiny, out, max_image_size=120)
    assert report["workspace"] == "built" and report["maps"] == "new"
    rec = pycolmap.Reconstruction(str(out / "workspace" / "sparse"))
    assert {max(c.width, c.height) for c in rec.cameras.values()} == {120}
    name = sorted(tiny["train"])[0]
    depth = read_array(out / "workspace" / "stereo" / "depth_maps" / f"{name}.geometric.bin")
    assert depth.shape == (90, 120)


def test_changed_model_or_images_rebuild_the_workspace(
    tiny: dict, paper_run: dict, tmp_path: Path
) -> None:
    """A re-run of the sparse stage (another model) or changed image contents."""
    model = tmp_path / "model"
    rec = pycolmap.Reconstruction(str(tiny["model"]))
    image = next(im for im in rec.images.values() if im.name.startswith("train/"))
    pose = image.cam_from_world()
    rec.frames[image.frame_id].rig_from_world = pycolmap.Rigid3d(
        pose.rotation, pose.translation + np.array([0.01, 0.0, 0.0])
    )
    model.mkdir()
    rec.write_binary(str(model))
    out = tmp_path / "run"
    shutil.copytree(paper_run["out"], out)
    assert _run(tiny, out, model=model)["workspace"] == "built"

    images = tmp_path / "images"
    shutil.copytree(tiny["images"], images)
    victim = images / sorted(tiny["train"])[1]
    cv2.imwrite(str(victim), cv2.imread(str(victim))[:, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 80])
    out2 = tmp_path / "run2"
    shutil.copytree(paper_run["out"], out2)
    assert _run(tiny, out2, images=images)["workspace"] == "built"


def test_same_inputs_reuse_everything_and_give_the_same_cloud(
    tiny: dict, paper_run: dict, tmp_path: Path
) -> None:
    out = tmp_path / "again"
    shutil.copytree(paper_run["out"], out)
    before = _maps(out / "workspace", "geometric")
    (out / "fused.ply").unlink()
    report = _run(tiny, out)
    assert report["workspace"] == "reused" and report["maps"] == "complete"
    assert _maps(out / "workspace", "geometric") == before  # nothing recomputed
    _assert_same_cloud(paper_run["out"] / "fused.ply", out / "fused.ply")


def test_killed_run_resumes_its_photometric_maps(
    tiny: dict, paper_run: dict, tmp_path: Path
) -> None:
    """As a SIGKILL in the middle of the stereo leaves it: the stamp not complete, some
    photometric maps written, no geometric ones. The rerun keeps the maps that exist,
    computes the rest and gives the uninterrupted run's cloud."""
    out = tmp_path / "killed"
    shutil.copytree(paper_run["out"], out)
    ws = out / "workspace"
    stamp = json.loads((ws / "stereo" / STEREO_STAMP).read_text())
    (ws / "stereo" / STEREO_STAMP).write_text(json.dumps({**stamp, "complete": False}))
    photometric = _maps(ws, "photometric")
    kept = dict(list(photometric.items())[:5])
    for name in photometric:
        if name not in kept:
            (ws / "stereo" / "depth_maps" / name).unlink()
    for p in (ws / "stereo" / "depth_maps").glob("*.geometric.bin"):
        p.unlink()
    for p in out.glob("fused.ply*"):
        p.unlink()
    report = _run(tiny, out)
    assert report["workspace"] == "reused" and report["maps"] == "resumed"
    after = _maps(ws, "photometric")
    assert set(after) == set(photometric)
    assert {k: after[k] for k in kept} == kept  # not matched again
    _assert_same_cloud(paper_run["out"] / "fused.ply", out / "fused.ply")


def test_changed_stereo_options_recompute_every_map(
    tiny: dict, paper_run: dict, tmp_path: Path
) -> None:
    out = tmp_path / "stereo"
    shutil.copytree(paper_run["out"], out)
    before = _maps(out / "workspace", "photometric")
    options = _options()
    options.stereo.ncc_threshold = 0.6
    report = reconstruct_dense(
        model_dir=tiny["model"],
        image_dir=tiny["images"],
        train=tiny["train"],
        workspace=out / "workspace",
        fused=out / "fused.ply",
        options=options,
    )
    assert report["workspace"] == "reused" and report["maps"] == "new"
    after = _maps(out / "workspace", "photometric")
    assert set(after) == set(before)
    assert all(after[k] != before[k] for k in before)
    stamp = json.loads((out / "workspace" / "stereo" / STEREO_STAMP).read_text())
    assert stamp["stereo"]["ncc_threshold"] == 0.6 and stamp["complete"] is True


# --------------------------------------------------------------------------------------------
# the map


def test_map_drops_the_points_only_queries_made(tiny: dict, paper_run: dict, tmp_path: Path):
    """Through the files reconstruct_dense wrote: the points removed are exactly those whose
    images, read independently through the workspace model's image order (the .vis indices
    are positions in its registered images), are all outside the train set. Here the train
    set is every other train image, so that many points are made by the others alone."""
    out = paper_run["out"]
    fused = out / "fused.ply"
    train = set(sorted(tiny["train"])[::2])
    report = build_map(
        cloud_path=fused,
        vis_path=Path(f"{fused}.vis"),
        images_path=Path(f"{fused}.images.txt"),
        train=train,
        out=tmp_path / "map.ply",
        options=MapOptions(),
    )
    rec = pycolmap.Reconstruction(str(out / "workspace" / "sparse"))
    order = [rec.image(i).name for i in rec.reg_image_ids()]
    assert order != sorted(order)  # the ids are permuted: a name-ordered list would differ
    visibility = read_visibility(Path(f"{fused}.vis"))
    query_only = sum(all(order[int(k)] not in train for k in idx) for idx in visibility)
    by_name = sorted(order)  # what a reader that ignored the file's order would use
    wrong = sum(all(by_name[int(k)] not in train for k in idx) for idx in visibility)
    assert query_only > 0 and wrong != query_only  # the check below can fail
    assert report["query_only_removed"] == query_only
    assert report["points"] == len(read_point_cloud(tmp_path / "map.ply"))
    assert report["input_points"] == len(read_point_cloud(fused))
    with pytest.raises(InputError, match="only 0 points left"):
        build_map(
            cloud_path=fused,
            vis_path=Path(f"{fused}.vis"),
            images_path=Path(f"{fused}.images.txt"),
            train=set(),
            out=tmp_path / "empty.ply",
            options=MapOptions(),
        )
    assert not (tmp_path / "empty.ply").exists()


def plane_with_outliers(n: int = 60, outliers: int = 4) -> PointCloud:
    g = np.linspace(0.0, 1.0, n)
    xx, yy = np.meshgrid(g, g)
    pts = np.c_[xx.ravel(), yy.ravel(), np.zeros(n * n)]
    far = np.array([[0.5, 0.5, 5.0 + i] for i in range(outliers)])
    pts = np.vstack([pts, far])
    return PointCloud(pts, np.full((len(pts), 3), 128, np.uint8))


def _meta(path: Path, scanner: bool) -> Path:
    path.write_text(json.dumps({"name": "x", "files": {"scanner": scanner}}))
    return path


def test_scanner_cloud_becomes_the_map(tmp_path: Path) -> None:
    scanner = write_ply(tmp_path / "scanner.ply", plane_with_outliers())
    report = build_map(
        cloud_path=scanner_cloud(_meta(tmp_path / "dataset.json", True), scanner),
        out=tmp_path / "map.ply",
        options=MapOptions(),
    )
    assert "query_only_removed" not in report
    assert report["sor_removed"] == 4
    assert read_point_cloud(tmp_path / "map.ply").points[:, 2].max() < 1e-6
    assert report["median_spacing"] == pytest.approx(1 / 59, rel=1e-3)


def test_missing_scanner_is_a_clear_error(tmp_path: Path) -> None:
    """dataset.json decides, not the file: a scanner.ply the dataset says it lacks (the
    empty one ingestion writes, or a stale one) is refused."""
    scanner = write_ply(tmp_path / "scanner.ply", plane_with_outliers())
    with pytest.raises(InputError, match="has no scanner point cloud"):
        scanner_cloud(_meta(tmp_path / "dataset.json", False), scanner)
