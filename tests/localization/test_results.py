"""The localization results files: chunks of the queries, empty chunks, the merge into
poses.csv, the inlier matches, the queries' SIFT a refiner reuses."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from descloc.errors import MissingInputError
from descloc.localization.results import (
    OUTPUT_COLUMNS,
    POSE_COLUMNS,
    QueryResult,
    chunk_queries,
    merge_chunks,
    read_features,
    read_inliers,
    read_local_poses,
    write_features,
    write_inliers,
    write_results,
)
from descloc.sfm.sift import Features2D


def test_inliers_and_features_come_back_per_query(tmp_path: Path) -> None:
    """Each registered query's inliers and each extracted query's SIFT come back under its
    name, to the bit; a failed query has no inliers, a query without SIFT no features."""
    rng = np.random.default_rng(3)
    far = np.array([4.5e6, 5.4e5, 312.25])  # float64 survives the file
    a = QueryResult("query/a.jpg", True, np.eye(3), np.zeros(3), 3, 9, 1.0,
                    inlier_points2D=rng.uniform(0, 640, (3, 2)),
                    inlier_points3D=far + rng.normal(size=(3, 3)))  # fmt: skip
    a.features = Features2D(rng.uniform(0, 640, (5, 2)).astype(np.float32),
                            rng.uniform(1, 9, 5).astype(np.float32),
                            rng.integers(0, 256, (5, 128)).astype(np.uint8))  # fmt: skip
    b = QueryResult("query/b.jpg", False, reason="too few inliers")
    b.features = Features2D(np.zeros((1, 2), np.float32), np.ones(1, np.float32),
                            np.full((1, 128), 7, np.uint8))  # fmt: skip
    c = QueryResult("query/c.jpg", False, reason="error: x")  # no SIFT
    write_inliers(tmp_path / "i.npz", [a, b, c])
    write_features(tmp_path / "f.npz", [c, b, a])
    inliers = read_inliers([tmp_path / "i.npz"])
    assert list(inliers) == ["query/a.jpg"]
    np.testing.assert_array_equal(inliers["query/a.jpg"][1], a.inlier_points3D)
    np.testing.assert_allclose(inliers["query/a.jpg"][0], a.inlier_points2D, atol=1e-4)
    feats = read_features(tmp_path / "f.npz")
    assert sorted(feats) == ["query/a.jpg", "query/b.jpg"]
    for r in (a, b):
        for key in ("points2D", "scales", "descriptors"):
            mine, back = getattr(r.features, key), getattr(feats[r.image], key)
            assert back.dtype == mine.dtype, key
            np.testing.assert_array_equal(back, mine)
    with pytest.raises(MissingInputError, match="No query features at"):
        read_features(tmp_path / "none.npz")


def _split(tmp_path: Path, n_query: int = 7) -> Path:
    rows = [(f"train/{i:03d}.jpg", "train") for i in range(5)]
    rows += [(f"query/{i:03d}.jpg", "query") for i in range(n_query)]
    pd.DataFrame(rows, columns=["image", "split"]).to_csv(tmp_path / "split.csv", index=False)
    return tmp_path


def test_chunks_partition_the_queries(tmp_path: Path) -> None:
    split = _split(tmp_path) / "split.csv"
    parts = [chunk_queries(split, k, 3) for k in range(3)]
    flat = sorted(sum(parts, []))
    assert flat == sorted(f"query/{i:03d}.jpg" for i in range(7))
    assert all(parts) and len(set(flat)) == 7
    with pytest.raises(ValueError, match="outside"):
        chunk_queries(split, 3, 3)


def test_more_chunks_than_queries_give_valid_empty_chunks(tmp_path: Path) -> None:
    """A one-query dataset with the default 2 chunks: the second chunk is a table with the
    poses.csv columns and no rows, and the merge gives the one query (before the fix: empty
    files and 'No columns to parse from file' at the merge)."""
    split = _split(tmp_path, n_query=1) / "split.csv"
    assert chunk_queries(split, 1, 2) == []
    ok = QueryResult("query/000.jpg", True, np.eye(3), np.array([1.0, 2, 3]), 40, 100, 1.5)
    write_results(tmp_path / "0.csv", [ok])
    write_results(tmp_path / "1.csv", [])
    write_inliers(tmp_path / "1.inliers.npz", [])
    assert list(pd.read_csv(tmp_path / "1.csv").columns) == [*POSE_COLUMNS, "reason"]
    chunks = [tmp_path / "0.csv", tmp_path / "1.csv"]
    merge_chunks(chunks, tmp_path / "p.csv", tmp_path / "d.csv", frame_offset=np.zeros(3))
    poses = pd.read_csv(tmp_path / "p.csv")
    assert list(poses.columns) == OUTPUT_COLUMNS and poses.image.tolist() == ["query/000.jpg"]
    assert read_inliers([tmp_path / "1.inliers.npz"]) == {}
    # every chunk empty (no queries at all): still a valid, empty poses.csv
    merge_chunks([tmp_path / "1.csv"], tmp_path / "p2.csv", tmp_path / "d2.csv", frame_offset=0)
    assert list(pd.read_csv(tmp_path / "p2.csv").columns) == OUTPUT_COLUMNS


def test_poses_leave_in_the_users_frame_to_the_millimetre(tmp_path: Path) -> None:
    """Chunks in the local frame, poses.csv in the user's (survey coordinates 10^6 m away):
    t - R o and the camera centre c + o, to well under 1 mm, and read_local_poses gives the
    chunk's translation back (before: poses.csv had no centre and no offset, and its 10
    digits resolved 1 mm at 5.4e6 m)."""
    from scipy.spatial.transform import Rotation

    offset = np.array([512_300.0, 5_401_200.0, 300.0])
    R = Rotation.from_rotvec([0.3, -0.2, 1.1]).as_matrix()
    centre = np.array([12.3456789, -3.2109876, 1.55])
    ok = QueryResult("q.jpg", True, R, -R @ centre, 40, 100, 1.5)
    no = QueryResult("r.jpg", False, reason="too few inliers")
    write_results(tmp_path / "0.csv", [ok, no])
    merge_chunks([tmp_path / "0.csv"], tmp_path / "p.csv", tmp_path / "d.csv",
                 frame_offset=offset)  # fmt: skip
    poses = pd.read_csv(tmp_path / "p.csv").set_index("image")
    got = poses.loc["q.jpg", ["cx", "cy", "cz"]].to_numpy(float)
    np.testing.assert_allclose(got, centre + offset, rtol=0, atol=1e-6)
    # as a user reads it: the rotation from the file's quaternion, the centre -R^T t
    R_file = Rotation.from_quat(poses.loc["q.jpg", ["qw", "qx", "qy", "qz"]].to_numpy(float),
                                scalar_first=True).as_matrix()  # fmt: skip
    t_user = poses.loc["q.jpg", ["tx", "ty", "tz"]].to_numpy(float)
    np.testing.assert_allclose(-R_file.T @ t_user, centre + offset, rtol=0, atol=1e-6)
    assert poses.loc["r.jpg", ["tx", "cx"]].isna().all()
    local = read_local_poses(tmp_path / "p.csv", offset).set_index("image")
    np.testing.assert_allclose(local.loc["q.jpg", ["tx", "ty", "tz"]].to_numpy(float),
                               -R @ centre, rtol=0, atol=1e-6)  # fmt: skip
