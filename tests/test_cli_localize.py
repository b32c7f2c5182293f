"""``python -m descloc.cli localize``: its arguments, the photos' names and intrinsics, its
outputs, and one clear line (exit status 2) for each kind of bad input. Localizing against a
trained map is tested on the workflow's own run (tests/workflow/test_run_outputs.py)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from descloc import cli, cli_localize, cli_photos
from descloc.errors import InputError
from descloc.localization.intrinsics import EXIF_IFD, FOCAL_LENGTH_35MM
from descloc.localization.results import OUTPUT_COLUMNS, QueryResult
from descloc.paths import DatasetPaths

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def root(tmp_path: Path) -> Path:
    """A repository root with the project's configuration and no results."""
    (tmp_path / "repo" / "config").mkdir(parents=True)
    shutil.copy(REPO / "config" / "datasets.yaml", tmp_path / "repo" / "config")
    return tmp_path / "repo"


def _photo(path: Path, size: tuple[int, int] = (64, 48), f35: float | None = None) -> Path:
    """Random pixels (EXIF FocalLengthIn35mmFilm ``f35``: PIL writes EXIF to JPEG only)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    exif = Image.Exif()
    if f35 is not None:
        exif.get_ifd(EXIF_IFD)[FOCAL_LENGTH_35MM] = f35
    rng = np.random.default_rng(len(str(path)))
    Image.fromarray(rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)).save(
        path, exif=exif
    )
    return path


def _dataset(d: DatasetPaths, names: list[str]) -> None:
    """A normalised dataset with cameras.csv for ``names`` (its images random pixels)."""
    for name in names:
        _photo(d.images / name)
    pd.DataFrame(
        [{"image": n, "model": "PINHOLE", "width": 64, "height": 48, "params": "50 51 32 24"}
         for n in names]
    ).to_csv(d.cameras, index=False)  # fmt: skip
    d.meta.write_text(json.dumps({"name": d.dataset, "files": {"cameras": True}}))


def _run(capsys: pytest.CaptureFixture[str], *argv: object) -> tuple[int, str, str]:
    code = cli.main(["localize", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def test_arguments() -> None:
    parser = cli.argparse.ArgumentParser()
    cli_localize.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["localize", "--dataset", "x", "--configfile", "one.yaml",
                              "--camera", "SIMPLE_PINHOLE,640,480,500,320,240", "--configfile",
                              "two.yaml", "--method", "sfm_baseline", "a.jpg", "dir"])  # fmt: skip
    assert args.photos == [Path("a.jpg"), Path("dir")]
    assert args.camera.params == (500.0, 320.0, 240.0) and args.method == "sfm_baseline"
    assert args.configfile == [Path("one.yaml"), Path("two.yaml")]
    assert args.out is None and args.figure is False and args.default_focal_factor is None
    # as snakemake takes it: several files after one --configfile, the photos after a --
    args = parser.parse_args(["localize", "--dataset", "x", "--configfile", "one.yaml",
                              "two.yaml", "--configfile", "three.yaml", "--", "a.jpg"])  # fmt: skip
    assert args.configfile == [Path("one.yaml"), Path("two.yaml"), Path("three.yaml")]
    assert args.photos == [Path("a.jpg")]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--camera", "FISH,1,2"], "unknown camera model 'FISH'"),
        (["--method", "colmap"], "invalid choice: 'colmap'"),
    ],
)
def test_bad_arguments_exit_2_with_the_reason(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["localize", "--dataset", "synthetic", "p.jpg", *argv])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_missing_trained_files_are_one_line_naming_the_file(
    root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    photo = _photo(tmp_path / "p.jpg")
    code, out, err = _run(capsys, "--root", root, "--dataset", "synthetic", photo)
    model = DatasetPaths("synthetic", base=root).model
    assert code == 2 and out == ""
    assert err.strip() == (
        f"descloc localize: no SfM model of dataset 'synthetic' at {model}: train the map first "
        "(snakemake --cores N -- results/synthetic/localize/descriptor_matcher/poses.csv)"
    )
    model.mkdir(parents=True)  # the next file it reads
    DatasetPaths("synthetic", base=root).meta.parent.mkdir(parents=True)
    DatasetPaths("synthetic", base=root).meta.write_text("{}")
    code, _, err = _run(capsys, "--root", root, "--dataset", "synthetic", "--method",
                        "sfm_baseline", photo)  # fmt: skip
    assert code == 2 and "no baseline index of dataset 'synthetic'" in err
    assert str(DatasetPaths("synthetic", base=root).baseline_index) in err


@pytest.mark.parametrize("kind", ["missing", "unreadable", "empty folder"])
def test_bad_photos_are_one_line_naming_the_file(
    kind: str, root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.jpg"
    if kind == "unreadable":
        bad.write_text("not a photo")
    elif kind == "empty folder":
        bad = tmp_path / "folder"
        bad.mkdir()
        (bad / "notes.txt").write_text("x")
    good = _photo(tmp_path / "good.jpg")
    code, _, err = _run(capsys, "--root", root, "--dataset", "synthetic", good, bad)
    assert code == 2 and len(err.strip().splitlines()) == 1 and str(bad) in err, err


def test_configuration_problems_exit_2(
    root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    photo = _photo(tmp_path / "p.jpg")
    code, _, err = _run(capsys, "--root", root, "--dataset", "nosuch", photo)
    assert code == 2 and "Unknown dataset 'nosuch'" in err
    code, _, err = _run(capsys, "--root", root, "--dataset", "synthetic", "--configfile",
                        tmp_path / "none.yaml", "--", photo)  # fmt: skip
    assert code == 2 and "none.yaml" in err
    # --configfile is merged over config/datasets.yaml: it can switch the refinement off
    off = tmp_path / "off.yaml"
    off.write_text("datasets: {synthetic: {overrides: {refine: {enabled: false}}}}\n")
    code, _, err = _run(capsys, "--root", root, "--dataset", "synthetic", "--configfile", off,
                        "--method", "descriptor_matcher_refined", photo)  # fmt: skip
    assert code == 2 and "refinement switched off" in err
    code, _, err = _run(capsys, "--root", root, "--dataset", "synthetic", "--configfile", off,
                        "--method", "descriptor_matcher", photo)  # fmt: skip
    assert code == 2 and "no SfM model" in err  # the other methods are still there


def test_photo_names(tmp_path: Path) -> None:
    d = DatasetPaths("x", base=tmp_path)
    own = _photo(d.images / "query" / "0001.png")
    folder = tmp_path / "new"
    a, b = _photo(folder / "a.jpg"), _photo(folder / "sub" / "b.JPG")
    (folder / "notes.txt").write_text("not a photo")
    single = _photo(tmp_path / "elsewhere" / "c.png")
    got = cli_photos.collect_photos([own, folder, single], d.images)
    assert got == [("query/0001.png", own), ("a.jpg", a), ("sub/b.JPG", b), ("c.png", single)]
    # a folder inside the dataset's images: the dataset's names
    assert cli_photos.collect_photos([d.images / "query"], d.images) == [("query/0001.png", own)]
    with pytest.raises(InputError, match="would both be named 'a.jpg'"):
        cli_photos.collect_photos([folder, _photo(tmp_path / "other" / "a.jpg")], d.images)


def test_intrinsics_in_order(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    from descloc.localization.intrinsics import parse_camera

    d = DatasetPaths("x", base=tmp_path)
    d.images.mkdir(parents=True)
    _dataset(d, ["query/0001.png", "query/0002.jpg"])
    own = d.images / "query" / "0001.png"
    copy = tmp_path / "copy" / "query" / "0001.png"  # the same bytes elsewhere: the same image
    copy.parent.mkdir(parents=True)
    shutil.copy(own, copy)
    impostor = _photo(tmp_path / "imp" / "query" / "0002.jpg", f35=28)  # same name, new bytes
    bare = _photo(tmp_path / "bare.png")
    got = cli_photos.resolve_intrinsics(
        [("query/0001.png", own), ("query/0001.png", copy), ("query/0002.jpg", impostor),
         ("bare.png", bare)], d,
    )  # fmt: skip
    for k in (0, 1):
        assert got[k].intrinsics.camera.params == (50.0, 51.0, 32.0, 24.0)
        assert got[k].intrinsics.source == "the dataset's camera of query/0001.png"
    assert got[2].intrinsics.camera.model == "SIMPLE_PINHOLE"  # from EXIF, not the dataset's
    assert got[2].intrinsics.camera.params[0] == pytest.approx(28 / np.hypot(36, 24) * 80)
    assert "FocalLengthIn35mmFilm" in got[2].intrinsics.source
    assert got[3].intrinsics.camera is None
    assert got[3].intrinsics.source.startswith("no intrinsics: no EXIF focal length")
    photos = [("query/0001.png", own), ("bare.png", bare)]
    guessed = cli_photos.resolve_intrinsics([photos[1]], d, focal_factor=1.2)[0].intrinsics
    assert guessed.camera.params == (1.2 * 64, 32.0, 24.0)
    assert "guessing f = 1.2" in caplog.text
    given = parse_camera("SIMPLE_PINHOLE,64,48,70,32,24")
    forced = cli_photos.resolve_intrinsics(photos[:1], d, camera=given)[0].intrinsics
    assert forced.camera == given and forced.source == "--camera"
    other = parse_camera("SIMPLE_PINHOLE,640,480,70,32,24")
    wrong = cli_photos.resolve_intrinsics(photos[:1], d, camera=other)[0].intrinsics
    assert wrong.camera is None and "the photo is 64x48, --camera 640x480" in wrong.source


def test_outputs(tmp_path: Path) -> None:
    R = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
    t = np.array([1.0, 2.0, -3.0])
    results = [
        QueryResult("a.jpg", True, R, t, inliers=40, matches=100, seconds=1.5,
                    timing={"sift": 0.5}, pairs_scored=498_000),
        QueryResult("b.jpg", False, seconds=0.5, reason="too few inliers"),
    ]  # fmt: skip
    photos = [cli_photos.Photo(n, tmp_path / n, cli_photos.Intrinsics(None, s))
              for n, s in (("a.jpg", "EXIF"), ("b.jpg", "--camera"))]  # fmt: skip
    offset = np.array([512_000.0, 5_401_000.0, 0.0])  # the user's frame: survey coordinates
    cli_localize.write_outputs(tmp_path / "out", results, photos, offset)
    poses = pd.read_csv(tmp_path / "out" / "poses.csv")
    assert list(poses.columns) == OUTPUT_COLUMNS
    np.testing.assert_allclose(poses.loc[0, ["cx", "cy", "cz"]].to_numpy(float),
                               -R.T @ t + offset, rtol=0, atol=1e-6)  # fmt: skip
    np.testing.assert_allclose(poses.loc[0, ["tx", "ty", "tz"]].to_numpy(float),
                               t - R @ offset, rtol=0, atol=1e-6)  # fmt: skip
    assert poses.loc[1, ["cx", "cy", "cz"]].isna().all() and not poses.registered[1]
    details = pd.read_csv(tmp_path / "out" / "details.csv")
    assert details.reason.fillna("").tolist() == ["", "too few inliers"]
    assert details.intrinsics.tolist() == ["EXIF", "--camera"]
    assert details.seconds_sift[0] == 0.5
    # the pairs the forest scored are a count, not a time
    assert list(details.columns[-6:]) == [
        "seconds_sift", "pairs_scored", "reason", "path", "intrinsics", "focal_px"
    ]  # fmt: skip
    assert details.focal_px.isna().all()  # neither photo had a camera
    assert details.pairs_scored[0] == 498_000 and "seconds_pairs" not in details.columns
    assert (tmp_path / "out" / "details.csv").read_text().splitlines()[1].count(",498000,") == 1
    assert details.path.tolist() == [str(tmp_path / "a.jpg"), str(tmp_path / "b.jpg")]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--camera", "SIMPLE_PINHOLE,64,48,-525,32,24"], "--camera: SIMPLE_PINHOLE focal length "
         "-525 px is not positive"),
        (["--camera", "PINHOLE,64,48,50,50,320,24"], "principal point (320, 24) is outside"),
        (["--default-focal-factor", "0.01"], "--default-focal-factor 0.01: a field of view of "
         "178 deg across the larger side, outside 10-150 deg"),
        (["--default-focal-factor", "1e6"], "outside 10-150 deg"),
    ],
)  # fmt: skip
def test_cameras_that_cannot_be_are_refused_before_anything(
    argv: list[str], message: str, root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    photo = _photo(tmp_path / "p.jpg")
    code, out, err = _run(capsys, "--root", root, "--dataset", "synthetic", *argv, photo)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert message in err


def test_exif_focal_that_cannot_be(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    d = DatasetPaths("x", base=tmp_path)
    bad = _photo(tmp_path / "wide.jpg", (640, 480), f35=1)  # f = 18.5 px: 173 degrees
    photos = [("wide.jpg", bad)]
    with pytest.raises(InputError, match=r"wide\.jpg: .*field of view 173 deg.*--estimate-focal"):
        cli_photos.resolve_intrinsics(photos, d)
    guessed = cli_photos.resolve_intrinsics(photos, d, focal_factor=1.2)[0]
    assert guessed.intrinsics.camera.params == (768.0, 320.0, 240.0)
    assert "field of view 173 deg" in caplog.text
    estimated = cli_photos.resolve_intrinsics(photos, d, estimate_focal=True)[0]
    assert estimated.estimate_focal and estimated.intrinsics.camera.params[0] == 768.0
    assert estimated.intrinsics.source.startswith("estimated with the pose from f = 768 px")


@pytest.mark.parametrize("kind", ["truncated", "no scan data", "control character"])
def test_photos_are_read_whole(
    kind: str, root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = _photo(tmp_path / "src.jpg").read_bytes()
    bad = tmp_path / ("bad\n.jpg" if kind == "control character" else "bad.jpg")
    end = {"truncated": len(data) // 2, "no scan data": data.index(b"\xff\xda")}.get(kind)
    bad.write_bytes(data[:end])
    code, out, err = _run(capsys, "--root", root, "--dataset", "synthetic", tmp_path / "src.jpg",
                          bad)  # fmt: skip
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert ("control character" in err) if kind == "control character" else (str(bad) in err)


def test_a_dangling_link_in_a_folder_is_named(tmp_path: Path) -> None:
    folder = tmp_path / "new"
    _photo(folder / "a.jpg")
    (folder / "b.jpg").symlink_to(tmp_path / "gone.jpg")
    with pytest.raises(InputError, match=r"b\.jpg: a link to .*gone\.jpg, which does not exist"):
        cli_photos.collect_photos([folder], tmp_path / "images")


def test_figures_and_out_are_checked_before_anything(
    root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a, b = _photo(tmp_path / "x.jpg"), _photo(tmp_path / "x.png")
    code, out, err = _run(capsys, "--root", root, "--dataset", "synthetic", "--figure", a, b)
    assert code == 2 and out == ""
    assert "x.jpg and x.png would both write the figure figures/x.png" in err
    taken = tmp_path / "out.csv"
    taken.write_text("mine")
    code, out, err = _run(capsys, "--root", root, "--dataset", "synthetic", "--out", taken, a)
    assert code == 2 and out == "" and taken.read_text() == "mine"
    assert err.strip() == f"descloc localize: --out {taken} is a file, not a folder"
