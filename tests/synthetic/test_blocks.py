"""A synthetic scene of any size: further blocks of street, each its own, photos along all of it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from descloc.synthetic.layout import BLOCK_LENGTH, build_scene
from descloc.synthetic.scene import SceneOptions, generate_scene
from descloc.synthetic.trajectory import trajectory


def _holes(blocks: int) -> dict[str, list[tuple]]:
    """Each facade's quads, in its own frame's s (along the wall) and z, rounded."""
    b, facades = build_scene(10.0, blocks)
    out: dict[str, list[tuple]] = {}
    for f in facades:
        o, r, n = (np.asarray(f[k]) for k in ("origin", "right", "normal"))
        quads = []
        for ci, a0, a1, b0, b1 in b.quads:
            c = b.charts[ci]
            p = c.tl + (a0 + a1) / 2 * c.u + (b0 + b1) / 2 * c.v - o
            if abs(p @ n) < 1.0 and 0.05 < p @ r < f["length"] - 0.05:  # on this facade
                quads.append((round(float(p @ r), 2), round(float(p[2]), 2), c.kind))
        out[f["name"]] = sorted(quads)
    return out


def test_one_block_is_the_street_corner_unchanged() -> None:
    b1, f1 = build_scene(10.0)
    b2, f2 = build_scene(10.0, blocks=1)
    assert [f["name"] for f in f1] == ["A", "B"] and f1 == f2
    assert b1.quads == b2.quads and len(b1.charts) == len(b2.charts)
    b3, f3 = build_scene(10.0, blocks=3)
    # the corner's charts come first and are the same, so their textures (seeded by chart
    # index) are the default scene's
    assert b3.quads[: len(b1.quads)] == b1.quads
    for c, d in zip(b1.charts, b3.charts, strict=False):
        assert c.kind == d.kind and np.allclose(c.tl, d.tl) and c.params == d.params
    with pytest.raises(ValueError, match="blocks"):
        build_scene(10.0, blocks=0)


def test_each_block_continues_the_street_with_its_own_facade() -> None:
    holes = _holes(4)
    b, facades = build_scene(10.0, 4)
    names = [f["name"] for f in facades]
    assert names == ["A", "B", "A1", "A2", "A3"]
    for k, f in enumerate(facades[2:], start=1):
        # in the plane y = 0, facing +y, covering x in [32 k, 32 (k + 1)]
        xs = sorted([f["origin"][0], f["origin"][0] + f["length"] * f["right"][0]])
        assert xs == [BLOCK_LENGTH * k, BLOCK_LENGTH * (k + 1)]
        assert f["origin"][1] == 0 and f["normal"] == [0.0, 1.0, 0.0]
    # not one pattern repeated: each block's openings differ from every other block's and
    # from facade A's; heights differ somewhere
    layouts = [tuple(holes[n]) for n in ("A", "A1", "A2", "A3")]
    assert len(set(layouts)) == 4
    assert len({f["height"] for f in facades[2:]}) > 1
    # a block is the same in every scene that has it (its layout is seeded by its index)
    assert _holes(2)["A1"] == holes["A1"]
    # the ground covers the whole street, in charts small enough for the atlas
    ground = [c for c in b.charts if c.kind == "ground"]
    assert sum(c.width_m * c.height_m for c in ground) == pytest.approx(4 * 32 * 22)
    assert max(c.width_m for c in ground) <= BLOCK_LENGTH


def test_the_photos_spread_over_the_whole_street() -> None:
    for query in (False, True):
        one = trajectory(np.random.default_rng(4), 40, query)
        four = trajectory(np.random.default_rng(4), 160, query, blocks=4)
        c1 = np.array([p.center for p in one])
        c4 = np.array([p.center for p in four])
        assert c1[:, 0].max() < BLOCK_LENGTH
        assert c4[:, 0].max() > 3 * BLOCK_LENGTH + 20  # into the last block
        # the same density of photos along the path
        step1 = np.median(np.linalg.norm(np.diff(c1, axis=0), axis=1))
        step4 = np.median(np.linalg.norm(np.diff(c4, axis=0), axis=1))
        assert step4 == pytest.approx(step1, rel=0.35)
        # the corner's end of the path is the same
        assert np.abs(c4[-5:, :2] - c1[-5:, :2]).max() < 1.0


@pytest.mark.slow
def test_a_larger_scene_is_rendered_and_seen(tmp_path: Path) -> None:
    opts = SceneOptions(n_train=6, n_query=2, blocks=3, width=96, height=72, focal=78.75,
                        scanner_points=2000, texels_per_m=10.0)  # fmt: skip
    out = generate_scene(tmp_path / "s", opts, threads=2)
    meta = json.loads((out / "scene.json").read_text())
    assert meta["options"]["blocks"] == 3
    assert meta["extent"]["max"][0] == pytest.approx(3 * BLOCK_LENGTH)
    assert meta["counts"]["scanner_points"] == 3 * 2000  # per block of street
    assert meta["min_hit_fraction"] > 0.6
    with pytest.raises(ValueError, match="blocks"):
        generate_scene(tmp_path / "x", SceneOptions(blocks=0))
