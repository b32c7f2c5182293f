"""Split policies: official, seeded random, every n-th, list, and the frame stride."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from descloc.data import ImageRecord
from descloc.datasets.split import SplitOptions, assign_split
from descloc.utils.geometry import Pose


def records(n: int, *, posed: set[int] | None = None) -> list[ImageRecord]:
    out = []
    for i in range(n):
        pose = Pose(np.eye(3), np.zeros(3)) if posed is None or i in posed else None
        out.append(ImageRecord(name=f"{i:04d}.jpg", source=Path("/x"), cam_from_world=pose))
    return out


def test_every_nth_takes_index_0_5_10():
    out = assign_split(records(25), SplitOptions(method="every_nth", step=5), seed=0, dataset="d")
    queries = [r.name for r in out if r.split == "query"]
    assert queries == ["0000.jpg", "0005.jpg", "0010.jpg", "0015.jpg", "0020.jpg"]


def test_every_nth_uses_sorted_names():
    imgs = records(10)[::-1]  # reversed input order
    out = assign_split(imgs, SplitOptions(method="every_nth", step=5), seed=0, dataset="d")
    assert [r.name for r in out if r.split == "query"] == ["0000.jpg", "0005.jpg"]


def test_random_is_seeded_and_ten_percent():
    a = assign_split(records(128), SplitOptions(method="random"), seed=3, dataset="d")
    b = assign_split(records(128), SplitOptions(method="random"), seed=3, dataset="d")
    c = assign_split(records(128), SplitOptions(method="random"), seed=4, dataset="d")
    qa = [r.name for r in a if r.split == "query"]
    assert len(qa) == 13
    assert qa == [r.name for r in b if r.split == "query"]
    assert qa != [r.name for r in c if r.split == "query"]


def test_random_queries_only_among_images_with_ground_truth():
    out = assign_split(
        records(100, posed=set(range(0, 100, 2))),
        SplitOptions(method="random", fraction=0.2),
        seed=0,
        dataset="d",
    )
    queries = [r for r in out if r.split == "query"]
    assert len(queries) == 20
    assert all(r.cam_from_world is not None for r in queries)


def test_official_requires_split_and_stride_applies():
    imgs = records(40)
    for i, r in enumerate(imgs):
        r.split = "train" if i < 30 else "query"
    out = assign_split(
        imgs, SplitOptions(method="official", stride={"train": 10, "query": 5}), seed=0, dataset="d"
    )
    assert [r.name for r in out if r.split == "train"] == ["0000.jpg", "0010.jpg", "0020.jpg"]
    assert [r.name for r in out if r.split == "query"] == ["0030.jpg", "0035.jpg"]
    with pytest.raises(ValueError, match="official"):
        assign_split(records(4), SplitOptions(method="official"), seed=0, dataset="d")


def test_list_split(tmp_path):
    lst = tmp_path / "queries.txt"
    lst.write_text("0001.jpg\n0003.jpg\n")
    out = assign_split(records(5), SplitOptions(method="list", query_list=lst), seed=0, dataset="d")
    assert [r.name for r in out if r.split == "query"] == ["0001.jpg", "0003.jpg"]
    lst.write_text("nope.jpg\n")
    with pytest.raises(ValueError, match="nope.jpg"):
        assign_split(records(5), SplitOptions(method="list", query_list=lst), seed=0, dataset="d")
