"""The localization results files: chunks of the queries, empty chunks, the merge into
poses.csv, the inlier matches."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from descloc.localization.results import (
    OUTPUT_COLUMNS,
    POSE_COLUMNS,
    QueryResult,
    chunk_queries,
    merge_chunks,
    read_inliers,
    read_local_poses,
    write_inliers,
    write_results,
)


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
