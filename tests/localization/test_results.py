"""The localization results files: chunks of the queries, empty chunks, the merge into
poses.csv, the inlier matches."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from descloc.localization.results import (
    POSE_COLUMNS,
    QueryResult,
    chunk_queries,
    merge_chunks,
    read_inliers,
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
    merge_chunks([tmp_path / "0.csv", tmp_path / "1.csv"], tmp_path / "p.csv", tmp_path / "d.csv")
    poses = pd.read_csv(tmp_path / "p.csv")
    assert list(poses.columns) == POSE_COLUMNS and poses.image.tolist() == ["query/000.jpg"]
    assert read_inliers([tmp_path / "1.inliers.npz"]) == {}
    # every chunk empty (no queries at all): still a valid, empty poses.csv
    merge_chunks([tmp_path / "1.csv"], tmp_path / "p2.csv", tmp_path / "d2.csv")
    assert list(pd.read_csv(tmp_path / "p2.csv").columns) == POSE_COLUMNS
