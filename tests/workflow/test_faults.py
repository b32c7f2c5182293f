"""Bad input through the workflow: each gives one clear line on the console naming the file,
key or image, no traceback, and nothing under a final output name. (Kills, reruns and
parameter changes on the reduced scene are tools/fault_suite.py's, run by .ci/run.)"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from fixtures.format_fixtures import ring_poses, write_middlebury, write_strecha
from fixtures.workflow_helpers import snakemake, write_user_config

pytestmark = pytest.mark.slow  # runs the workflow, a reconstruction or a rendering

K = np.array([[80.0, 0, 48], [0, 80.0, 32], [0, 0, 1]])


def _failed_step_lines(proc, step: str, dataset: str) -> list[str]:
    """The distinct error lines of a step (rule download retries once: the same line twice)."""
    marker = f"step {step} failed for dataset {dataset}"
    lines = [ln[ln.index(marker) :] for ln in proc.stderr.splitlines() if marker in ln]
    return sorted(set(lines))


def _ingest(tmp_path: Path, entry: dict) -> tuple[object, Path]:
    cfg = write_user_config(tmp_path, {"bad": entry})
    work = tmp_path / "work"
    proc = snakemake("results/bad/dataset/dataset.json", configfile=cfg, workdir=work)
    return proc, work


def _assert_one_clear_line(proc, work: Path, step: str, *needles: str) -> None:
    assert proc.returncode != 0
    lines = _failed_step_lines(proc, step, "bad")
    assert len(lines) == 1, proc.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    logs = "".join(p.read_text() for p in (work / "logs" / step).rglob("*.log"))
    assert logs and "Traceback" not in proc.stderr + logs


def _assert_no_dataset(work: Path) -> None:
    ds = work / "results" / "bad" / "dataset"
    names = ("split.csv", "cameras.csv", "gt_poses.csv", "scanner.ply", "images", "dataset.json")
    assert not [n for n in names if (ds / n).exists()]


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_non_finite_strecha_camera_centre(tmp_path: Path, value: str) -> None:
    root = write_strecha(tmp_path / "hj", ring_poses(10), K)
    cam = root / "gt_dense_cameras" / "0003.jpg.camera"
    lines = cam.read_text().splitlines()
    lines[7] = f"1.0 {value} 2.0"  # line 8: the camera centre
    cam.write_text("\n".join(lines) + "\n")
    proc, work = _ingest(
        tmp_path,
        {"format": "strecha", "source": {"path": str(root)}, "split": {"method": "every_nth"}},
    )
    _assert_one_clear_line(proc, work, "ingest", f"{cam}:8:")
    _assert_no_dataset(work)


def test_non_finite_middlebury_intrinsics(tmp_path: Path) -> None:
    root = write_middlebury(tmp_path / "temple", ring_poses(10), K)
    par = root / "templeR_par.txt"
    lines = par.read_text().splitlines()
    tok = lines[3].split()
    tok[1] = "nan"  # k11 (fx) of the third image: line 4
    lines[3] = " ".join(tok)
    par.write_text("\n".join(lines) + "\n")
    proc, work = _ingest(
        tmp_path,
        {"format": "middlebury", "source": {"path": str(root)}, "split": {"method": "every_nth"}},
    )
    _assert_one_clear_line(proc, work, "ingest", f"{par}:4:")
    _assert_no_dataset(work)


def test_query_without_ground_truth_names_the_image(tmp_path: Path) -> None:
    """Image 0005.jpg has no camera file and every_nth (step 5) makes it a query (before:
    a KeyError traceback at evaluate, after SfM, MVS and training)."""
    root = write_strecha(tmp_path / "hj", ring_poses(10), K)
    (root / "gt_dense_cameras" / "0005.jpg.camera").unlink()
    proc, work = _ingest(
        tmp_path,
        {
            "format": "strecha",
            "source": {"path": str(root)},
            "split": {"method": "every_nth", "step": 5},
        },
    )
    _assert_one_clear_line(proc, work, "ingest", "'0005.jpg'", "no ground-truth pose")
    _assert_no_dataset(work)


def test_reingesting_another_format_leaves_no_stale_files(tmp_path: Path) -> None:
    """The same folder ingested as Middlebury (with ground truth), then as a plain folder:
    the second ingestion has no ground truth and no intrinsics, and says so; its files hold
    no rows of the first (before: the old gt_poses.csv stayed and sparse aligned with it)."""
    import json

    import pandas as pd

    root = write_middlebury(tmp_path / "temple", ring_poses(10), K)
    entry = {
        "format": "middlebury",
        "source": {"path": str(root)},
        "split": {"method": "every_nth"},
    }
    proc, work = _ingest(tmp_path, entry)
    assert proc.returncode == 0, proc.stderr
    ds = work / "results" / "bad" / "dataset"
    assert len(pd.read_csv(ds / "gt_poses.csv")) == 10
    (ds / "stale.txt").write_text("left by hand")
    proc, work = _ingest(tmp_path, {**entry, "format": "folder"})
    assert proc.returncode == 0, proc.stderr
    meta = json.loads((ds / "dataset.json").read_text())
    assert meta["format"] == "folder"
    assert meta["files"] == {"cameras": False, "gt_poses": False, "scanner": False}
    assert pd.read_csv(ds / "gt_poses.csv").empty and pd.read_csv(ds / "cameras.csv").empty
    assert not (ds / "stale.txt").exists()  # ingestion owns the folder


def test_html_page_instead_of_an_archive(tmp_path: Path, server) -> None:
    srv, base = server
    (srv / "data.zip").write_text("<!DOCTYPE html><html><body>Sign in</body></html>")
    entry = {"format": "folder", "source": {"download": [{"url": f"{base}/data.zip"}]}}
    proc, work = _ingest(tmp_path, entry)
    _assert_one_clear_line(proc, work, "download", f"{base}/data.zip")
    assert "HTML" in (work / "logs/download/bad/data.zip.log").read_text()
    assert not (work / "resources/bad/downloads/data.zip").exists()
    assert not list((work / "resources/bad/downloads").glob(".*"))  # no temporary left


def test_body_cut_short_without_content_length(tmp_path: Path, server) -> None:
    import zipfile

    srv, base = server
    with zipfile.ZipFile(srv / "data.zip", "w") as zf:
        zf.writestr("top/a.bin", np.random.default_rng(0).bytes(50_000))
    # no sha256 given: the archive itself must be whole
    entry = {"format": "folder", "source": {"download": [{"url": f"{base}/cut/data.zip"}]}}
    proc, work = _ingest(tmp_path, entry)
    _assert_one_clear_line(proc, work, "download", f"{base}/cut/data.zip")
    assert not (work / "resources/bad/downloads/data.zip").exists()


def test_bad_download_filename_stops_the_parse_naming_the_key(tmp_path: Path) -> None:
    url = "http://127.0.0.1:9/data.zip"
    entry = {"format": "folder", "source": {"download": [{"url": url, "filename": ".."}]}}
    cfg = write_user_config(tmp_path, {"bad": entry})
    proc = snakemake("-n", "results/bad/dataset/dataset.json", configfile=cfg)
    assert proc.returncode != 0
    assert "datasets.bad.source.download.0.filename" in proc.stderr + proc.stdout
    assert "Traceback" not in proc.stderr


def test_wrong_sha256_leaves_nothing(tmp_path: Path, server) -> None:
    import zipfile

    srv, base = server
    with zipfile.ZipFile(srv / "data.zip", "w") as zf:
        zf.writestr("top/a.txt", "a")
    wrong = hashlib.sha256(b"something else").hexdigest()
    entry = {
        "format": "folder",
        "source": {"download": [{"url": f"{base}/data.zip", "sha256": wrong}]},
    }
    proc, work = _ingest(tmp_path, entry)
    _assert_one_clear_line(proc, work, "download", wrong)
    assert not (work / "resources/bad/downloads/data.zip").exists()
