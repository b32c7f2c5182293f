"""2D features: the query-time SIFT extractor gives the sparse stage's keypoints and
descriptors bit for bit (same COLMAP steps, same settings)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from descloc.sfm.sift import Features2D, SiftExtractor, SiftOptions


def _extract(image_dir: Path, names: list[str], options: SiftOptions) -> dict[str, Features2D]:
    """What a query's localization does: read, then extract, with the sparse stage's settings."""
    extractor = SiftExtractor(options)
    return {n: extractor.extract(extractor.read(image_dir / n)) for n in names}


def test_query_sift_equals_the_sparse_stage_features(
    small_synthetic: Path, small_sparse: Path
) -> None:
    from descloc.data import images_in, read_split
    from descloc.sfm.sift import read_database_features

    split = read_split(small_synthetic / "split.csv")
    names = [
        images_in(split, "train")[3],
        images_in(split, "query")[0],
    ]
    import hashlib

    before = hashlib.sha256((small_sparse / "database.db").read_bytes()).hexdigest()
    stored = read_database_features(small_sparse / "database.db", names)
    # reading must not write: a touched database.db would re-run every later step
    assert hashlib.sha256((small_sparse / "database.db").read_bytes()).hexdigest() == before
    fresh = _extract(small_synthetic / "images", names, SiftOptions(max_num_features=4096))
    for name in names:
        assert len(fresh[name]) == len(stored[name]) > 500
        np.testing.assert_array_equal(fresh[name].points2D, stored[name].points2D)
        np.testing.assert_array_equal(fresh[name].descriptors, stored[name].descriptors)
    other = _extract(small_synthetic / "images", names[:1], SiftOptions(max_num_features=1024))
    assert len(other[names[0]]) < len(stored[names[0]])  # the setting matters: same one needed


def test_query_sift_equals_colmaps_extraction_when_downscaled(
    small_synthetic: Path, tmp_path: Path
) -> None:
    """The in-process extractor against COLMAP's own controller (image reader, downscaling,
    SIFT, keypoints scaled back, database) with a max_image_size below the image size."""
    import pycolmap

    from descloc.data import read_split
    from descloc.sfm.sift import SiftExtractor, read_database_features, sift_extraction_options

    split = read_split(small_synthetic / "split.csv")
    names = split.image.iloc[:2].tolist()
    opts = SiftOptions(max_image_size=400, max_num_features=2048)
    pycolmap.extract_features(
        tmp_path / "db.db",
        small_synthetic / "images",
        image_names=names,
        camera_mode=pycolmap.CameraMode.PER_IMAGE,
        extraction_options=sift_extraction_options(opts),
        device=pycolmap.Device.cpu,
    )
    stored = read_database_features(tmp_path / "db.db", names)
    extractor = SiftExtractor(opts)
    for name in names:
        bitmap = extractor.read(small_synthetic / "images" / name)
        assert max(bitmap.width, bitmap.height) > 400  # the downscaling path is exercised
        fresh = extractor.extract(bitmap)
        assert len(fresh) == len(stored[name]) > 100
        np.testing.assert_array_equal(fresh.points2D, stored[name].points2D)
        np.testing.assert_array_equal(fresh.scales, stored[name].scales)
        np.testing.assert_array_equal(fresh.descriptors, stored[name].descriptors)
        assert fresh.points2D[:, 0].max() > 400  # in original pixels, not the thumbnail's
    with pytest.raises(FileNotFoundError, match="missing.jpg"):
        extractor.read(small_synthetic / "images" / "missing.jpg")


def test_a_later_first_octave_drops_only_the_finest_octaves(small_synthetic: Path) -> None:
    """first_octave 0 (the Descriptor-Matcher's query SIFT on synthetic) extracts the octaves of
    the sparse stage's pyramid from 0 up: no feature of the doubled image's scales (below
    1.6 px), the same coarsest octave (no larger features than the sparse stage's), and the
    features of the scales both have at the same places."""
    from descloc.data import images_in, read_split

    name = images_in(read_split(small_synthetic / "split.csv"), "query")[0]
    full = _extract(small_synthetic / "images", [name], SiftOptions())[name]
    later = _extract(small_synthetic / "images", [name], SiftOptions(first_octave=0))[name]
    assert 100 < len(later) < 0.5 * len(full)
    assert later.scales.min() >= 1.6 - 1e-3 > np.quantile(full.scales, 0.5)
    assert later.scales.max() <= full.scales.max() * 1.05  # no octave beyond the sparse's
    # each feature of the sparse stage's extraction above the doubled image's scales has one
    # of the later extraction within a pixel at about its scale
    big = full.scales >= 2.4
    d = np.linalg.norm(full.points2D[big][:, None] - later.points2D[None], axis=2)
    ratio = later.scales[None] / full.scales[big][:, None]
    found = ((d < 1.0) & (np.abs(np.log(ratio)) < 0.2)).any(axis=1)
    assert found.mean() > 0.9, found.mean()
    for bad in (-2, 3):
        with pytest.raises(ValueError, match="first_octave"):
            SiftExtractor(SiftOptions(first_octave=bad))
