"""The dense stage: the MVS workspace belongs to its inputs (rebuilt when the model, the
images, the mode or the image size change; depth maps cleared when the stereo options change;
a killed run resumes its own maps), all on real COLMAP undistortion, CPU stereo and fusion of a
tiny synthetic scene."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pycolmap
import pytest
from fixtures.mvs_scene import (
    run_tiny,
    tiny_options,
)

from descloc.mvs.colmap_io import read_array
from descloc.mvs.dense import STEREO_STAMP, WORKSPACE_STAMP, reconstruct_dense
from descloc.pointcloud.formats import read_point_cloud

pytestmark = pytest.mark.slow  # runs the workflow, a reconstruction or a rendering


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
    report = run_tiny(tiny, strict_out, mode="strict")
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
    report = run_tiny(tiny, out, max_image_size=120)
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
    assert run_tiny(tiny, out, model=model)["workspace"] == "built"

    images = tmp_path / "images"
    shutil.copytree(tiny["images"], images)
    victim = images / sorted(tiny["train"])[1]
    cv2.imwrite(str(victim), cv2.imread(str(victim))[:, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 80])
    out2 = tmp_path / "run2"
    shutil.copytree(paper_run["out"], out2)
    assert run_tiny(tiny, out2, images=images)["workspace"] == "built"


def test_same_inputs_reuse_everything_and_give_the_same_cloud(
    tiny: dict, paper_run: dict, tmp_path: Path
) -> None:
    out = tmp_path / "again"
    shutil.copytree(paper_run["out"], out)
    before = _maps(out / "workspace", "geometric")
    (out / "fused.ply").unlink()
    report = run_tiny(tiny, out)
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
    report = run_tiny(tiny, out)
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
    options = tiny_options()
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


def test_a_killed_rebuilds_partial_workspace_is_removed_when_the_old_one_is_reused(
    tmp_path: Path,
) -> None:
    """The workspace's stamp matches (reused), and a killed rebuild left workspace.partial
    beside it: it goes (before: only a rebuild removed it, so a reused workspace kept the
    killed run's undistorted images forever)."""
    from descloc.mvs.dense import (
        WORKSPACE_STAMP,
        DenseOptions,
        prepare_workspace,
        workspace_fingerprint,
    )
    from descloc.utils.io import write_model

    model, images, workspace = tmp_path / "model", tmp_path / "images", tmp_path / "ws"
    write_model(pycolmap.Reconstruction(), model)
    images.mkdir()
    options = DenseOptions()
    (workspace / "sparse").mkdir(parents=True)
    stamp = workspace_fingerprint(model, images, options)
    (workspace / WORKSPACE_STAMP).write_text(json.dumps(stamp))
    stale = tmp_path / "ws.partial"
    (stale / "images").mkdir(parents=True)
    (stale / "images" / "a.png").write_bytes(b"x" * 100)
    assert prepare_workspace(model, images, workspace, options)[1] is True  # reused
    assert not stale.exists()
