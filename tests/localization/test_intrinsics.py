"""A new photo's intrinsics: a camera given as text, the focal length from EXIF (written here
with PIL), COLMAP's guess from the image size."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from PIL import Image

from descloc.errors import InputError
from descloc.localization.intrinsics import (
    EXIF_IFD,
    FOCAL_LENGTH,
    FOCAL_LENGTH_35MM,
    FOCAL_PLANE_RESOLUTION_UNIT,
    FOCAL_PLANE_X_RESOLUTION,
    PIXEL_X_DIMENSION,
    default_camera,
    exif_camera,
    exif_focal_px,
    image_size,
    parse_camera,
)


def _photo(path: Path, size: tuple[int, int], tags: dict[int, object]) -> Path:
    exif = Image.Exif()
    ifd = exif.get_ifd(EXIF_IFD)
    ifd.update(tags)
    Image.new("RGB", size, "grey").save(path, exif=exif)
    return path


def test_parse_camera() -> None:
    cam = parse_camera("SIMPLE_PINHOLE,640,480,520,320,240")
    assert (cam.model, cam.width, cam.height, cam.params) == (
        "SIMPLE_PINHOLE", 640, 480, (520.0, 320.0, 240.0),
    )  # fmt: skip
    assert parse_camera("pinhole, 10, 8, 9, 9.5, 5, 4").params == (9.0, 9.5, 5.0, 4.0)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("SIMPLE_PINHOLE,640", "expected MODEL,WIDTH,HEIGHT"),
        ("FISH,640,480,1,2,3", "unknown camera model 'FISH'"),
        ("PINHOLE,640,480,1,2,3", "takes 4 parameters, got 3"),
        ("PINHOLE,640.5,480,1,2,3,4", "must be integers"),
        ("PINHOLE,0,480,1,2,3,4", "Invalid image size"),
    ],
)
def test_parse_camera_refuses(text: str, match: str) -> None:
    with pytest.raises(InputError, match=match):
        parse_camera(text)


def test_focal_length_from_the_35mm_equivalent_uses_the_diagonal() -> None:
    # a 3:2 photo: the diagonal's share is the width's (36 mm), whatever the orientation
    for w, h in ((3000, 2000), (2000, 3000)):
        f, source = exif_focal_px({FOCAL_LENGTH_35MM: 28, FOCAL_LENGTH: 4.2}, w, h)
        assert f == pytest.approx(28 / 36 * 3000)
        assert "FocalLengthIn35mmFilm 28 mm" in source
    f, _ = exif_focal_px({FOCAL_LENGTH_35MM: 26}, 4000, 3000)  # 4:3: by the diagonal
    assert f == pytest.approx(26 / math.hypot(36, 24) * 5000)


def test_focal_length_from_the_focal_plane_resolution() -> None:
    tags = {FOCAL_LENGTH: 5.0, FOCAL_PLANE_X_RESOLUTION: 250.0, FOCAL_PLANE_RESOLUTION_UNIT: 4}
    assert exif_focal_px(tags, 1000, 750)[0] == pytest.approx(5.0 * 250.0)  # per mm
    inch = {**tags, FOCAL_PLANE_RESOLUTION_UNIT: 2, FOCAL_PLANE_X_RESOLUTION: 2540.0}
    assert exif_focal_px(inch, 1000, 750)[0] == pytest.approx(5.0 * 100.0)
    # resized to half the width the camera wrote: half the pixels per mm
    resized = {**tags, PIXEL_X_DIMENSION: 2000}
    assert exif_focal_px(resized, 1000, 750)[0] == pytest.approx(5.0 * 125.0)


def test_no_focal_length_says_why() -> None:
    f, why = exif_focal_px({FOCAL_LENGTH: 4.0}, 100, 100)
    assert f is None and "sensor size is unknown" in why
    f, why = exif_focal_px({FOCAL_LENGTH_35MM: 0}, 100, 100)
    assert f is None and "no EXIF focal length" in why


def test_exif_camera_of_a_written_photo(tmp_path: Path) -> None:
    path = _photo(tmp_path / "p.jpg", (300, 200), {FOCAL_LENGTH_35MM: 28, FOCAL_LENGTH: 4.5})
    got = exif_camera(path)
    assert got.camera is not None
    assert (got.camera.model, got.camera.width, got.camera.height) == ("SIMPLE_PINHOLE", 300, 200)
    assert got.camera.params == pytest.approx((28 / 36 * 300, 150.0, 100.0))
    assert "FocalLengthIn35mmFilm" in got.source
    plain = tmp_path / "plain.png"
    Image.new("RGB", (64, 48)).save(plain)
    none = exif_camera(plain)
    assert none.camera is None and "no EXIF focal length" in none.source


def test_an_unreadable_photo_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "bad.jpg"
    bad.write_text("not a photo")
    with pytest.raises(InputError, match=r"bad\.jpg: not an image"):
        exif_camera(bad)
    with pytest.raises(InputError, match=r"bad\.jpg: not an image"):
        image_size(bad)


def test_default_camera() -> None:
    cam = default_camera(640, 480)
    assert cam.model == "SIMPLE_PINHOLE" and cam.params == (768.0, 320.0, 240.0)
    with pytest.raises(InputError, match="positive"):
        default_camera(640, 480, 0.0)


@pytest.mark.parametrize(
    ("camera", "match"),
    [
        # EXIF 35 mm focal 1 on 640x480: f = 18.5 px, a 173-degree field of view
        (("SIMPLE_PINHOLE", 640, 480, (18.5, 320.0, 240.0)), r"field of view 173 deg"),
        (("SIMPLE_PINHOLE", 640, 480, (1e6, 320.0, 240.0)), r"field of view 0.0367 deg"),
        (("SIMPLE_PINHOLE", 640, 480, (-525.0, 320.0, 240.0)), r"focal length -525 px"),
        (("PINHOLE", 640, 480, (525.0, 0.0, 320.0, 240.0)), r"focal length 0 px"),
        (("PINHOLE", 640, 480, (525.0, 525.0, 3200.0, 240.0)), r"principal point \(3200, 240\)"),
        (("SIMPLE_RADIAL", 640, 480, (525.0, 320.0, -1.0, 0.1)), r"principal point \(320, -1\)"),
        (("SIMPLE_PINHOLE", 64, 48, (50.0, 32.0, 24.0)), r"camera is 64x48, the photo 640x480"),
    ],
)
def test_check_camera_refuses_cameras_that_cannot_be(camera: tuple, match: str) -> None:
    from descloc.data import Camera
    from descloc.localization.intrinsics import check_camera

    model, w, h, params = camera
    with pytest.raises(InputError, match=r"^photo\.jpg: .*" + match):
        check_camera(Camera(model=model, width=w, height=h, params=params), 640, 480, "photo.jpg")


def test_check_camera_bounds_are_settings() -> None:
    from descloc.data import Camera
    from descloc.localization.intrinsics import FovBounds, check_camera

    cam = Camera(model="SIMPLE_PINHOLE", width=640, height=480, params=(525.0, 320.0, 240.0))
    assert check_camera(cam, 640, 480, "p.jpg") is cam  # 63.1 degrees across 640 px
    with pytest.raises(InputError, match=r"outside 70-150 deg \(min_fov_deg"):
        check_camera(cam, 640, 480, "p.jpg", FovBounds(70.0, 150.0))
    with pytest.raises(InputError, match="min_fov_deg must be"):
        FovBounds(0.0, 150.0)


def test_exif_focal_that_cannot_be_is_refused_naming_the_photo(tmp_path: Path) -> None:
    for f35, shown in ((1, "173 deg"), (1e6, "0.00198 deg")):
        path = _photo(tmp_path / "p.jpg", (640, 480), {FOCAL_LENGTH_35MM: f35})
        with pytest.raises(InputError, match=rf"p\.jpg: .*field of view {shown}"):
            exif_camera(path)


def test_bad_exif_units_are_refused_naming_the_photo(tmp_path: Path) -> None:
    tags = {FOCAL_LENGTH: 5.0, FOCAL_PLANE_X_RESOLUTION: 250.0, FOCAL_PLANE_RESOLUTION_UNIT: "abc"}
    path = _photo(tmp_path / "units.jpg", (64, 48), tags)
    with pytest.raises(InputError, match=r"units\.jpg: EXIF FocalPlaneResolutionUnit 'abc'"):
        exif_camera(path)
    path = _photo(tmp_path / "seven.jpg", (64, 48), {**tags, FOCAL_PLANE_RESOLUTION_UNIT: 7})
    with pytest.raises(InputError, match=r"seven\.jpg: EXIF FocalPlaneResolutionUnit 7"):
        exif_camera(path)
