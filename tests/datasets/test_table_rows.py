"""The normalised tables and the photos format's cameras.csv / ground_truth.csv (read by
:func:`descloc.data.read_cameras` and :func:`~descloc.data.read_gt_poses`):
an image given twice is refused naming both lines, not read as the last one."""

from __future__ import annotations

from pathlib import Path

import pytest

from descloc.data import read_cameras, read_gt_poses
from descloc.errors import InputError

CAMERAS = "image,model,width,height,params\n"
POSES = "image,qw,qx,qy,qz,tx,ty,tz\n"


@pytest.mark.parametrize(
    ("read", "header", "row", "other"),
    [
        (read_cameras, CAMERAS, "{},PINHOLE,640,480,500 500 320 240", "{},PINHOLE,640,480,1 1 1 1"),
        (read_gt_poses, POSES, "{},1,0,0,0,0,0,0", "{},1,0,0,0,5,5,5"),
    ],
    ids=["cameras", "poses"],
)
def test_an_image_given_twice_is_refused_naming_both_lines(tmp_path: Path, read, header, row,
                                                           other) -> None:  # fmt: skip
    path = tmp_path / "table.csv"
    rows = [row.format("a.jpg"), row.format("b.jpg"), other.format("a.jpg"), row.format("c.jpg")]
    path.write_text(header + "\n".join(rows) + "\n")
    with pytest.raises(InputError) as err:
        read(path)
    msg = str(err.value)
    assert f"{path}: image 'a.jpg' is on lines 2 and 4" in msg, msg
    assert "\n" not in msg
    path.write_text(header + "\n".join(rows[:2] + rows[3:]) + "\n")
    assert sorted(read(path)) == ["a.jpg", "b.jpg", "c.jpg"]  # one row each is read
