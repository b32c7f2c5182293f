"""The geometry of the synthetic street corner: facade frames, texture charts, solids, the layout.

World frame: metres, z up, the ground is the plane z = 0. Facade A lies in the plane y = 0
(x in [0, 32], 12 m tall, facing +y) and facade B in the plane x = 0 (y in [0, 22], 10 m tall,
facing +x); they meet at the origin at a right angle (an inner street corner). The facades have
recessed windows, shop windows and doorways, a cornice, pilasters, a canopy on pillars, a
balcony; boxes (a kiosk, a dumpster, crates, a cabinet, a bench, a planter, a lamp post, bollards)
stand on the ground (x in [0, 32], y in [0, 22]). The layout is fixed, without randomness.

A larger scene (``blocks`` > 1) continues the street beyond facade A's far end: block k
(k = 1, 2, ...) is a further facade in the plane y = 0 for x in [32 k, 32 (k + 1)], with its own
height, masonry, window grid, shop fronts, doorways and street furniture (drawn from a generator
seeded by k alone, so a block looks the same in every scene that has it), and its own ground.
The first block is the street corner itself, unchanged, so ``blocks`` = 1 is the default scene.

Every planar surface is a :class:`Chart` with its own texture; the mesh is made of rectangles
(quads) cut from the charts. Each box is also kept as a :class:`Solid`, so that points sampled
on surfaces hidden inside it can be dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

UP = np.array([0.0, 0.0, 1.0])
GROUND_X, GROUND_Y = 32.0, 22.0
BLOCK_LENGTH = GROUND_X  # metres of street that each further block adds along x


def unit(v: Any) -> Array:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


@dataclass(frozen=True)
class Frame:
    """A facade frame: s along the wall (left to right seen from the front), d out of the wall
    along its normal, z up."""

    origin: Array
    right: Array
    normal: Array

    def at(self, s: float, d: float, z: float) -> Array:
        return self.origin + s * self.right + d * self.normal + z * UP


@dataclass
class Chart:
    """A planar surface with its own texture: world = tl + a * u + b * v (a, b in metres)."""

    kind: str
    tl: Array
    u: Array
    v: Array
    width_m: float
    height_m: float
    tw: int  # texels along u
    th: int  # texels along v
    params: dict[str, Any] = field(default_factory=dict)
    ox: int = 0  # texel offset in the atlas
    oy: int = 0

    @property
    def normal(self) -> Array:
        return unit(np.cross(self.v, self.u))


@dataclass(frozen=True)
class Solid:
    """An oriented box; scanner points strictly inside one are hidden surfaces."""

    centre: Array
    axes: Array  # (3, 3) rows: unit axes
    half: Array  # (3,) half extents


class Builder:
    """Collects charts, textured quads and solids of the scene."""

    def __init__(self, tpm: float) -> None:
        self.tpm = tpm
        self.charts: list[Chart] = []
        self.quads: list[tuple[int, float, float, float, float]] = []  # chart, a0, a1, b0, b1
        self.solids: list[Solid] = []

    def surface(
        self, kind: str, tl: Array, u: Array, v: Array, w: float, h: float, **params: Any
    ) -> int:
        tw = max(2, math.ceil(w * self.tpm))
        th = max(2, math.ceil(h * self.tpm))
        self.charts.append(Chart(kind, tl, unit(u), unit(v), w, h, tw, th, dict(params)))
        return len(self.charts) - 1

    def rect(self, chart: int, a0: float, a1: float, b0: float, b1: float) -> None:
        self.quads.append((chart, a0, a1, b0, b1))

    def face(
        self, kind: str, centre: Array, normal: Array, u: Array, hu: float, hv: float, **params: Any
    ) -> None:
        """A rectangle facing ``normal`` with u to the viewer's right (v = u x normal, down)."""
        v = np.cross(u, normal)
        tl = centre - hu * u - hv * v
        c = self.surface(kind, tl, u, v, 2 * hu, 2 * hv, **params)
        self.rect(c, 0.0, 2 * hu, 0.0, 2 * hv)

    def box(
        self,
        f: Frame,
        s: tuple[float, float],
        d: tuple[float, float],
        z: tuple[float, float],
        kind: str,
        skip: tuple[str, ...] = (),
        **params: Any,
    ) -> None:
        """A solid box in facade coordinates; the back (on the wall) and the bottom (on the
        ground) are left out."""
        (s0, s1), (d0, d1), (z0, z1) = s, d, z
        sc, dc, zc = (s0 + s1) / 2, (d0 + d1) / 2, (z0 + z1) / 2
        hs, hd, hz = (s1 - s0) / 2, (d1 - d0) / 2, (z1 - z0) / 2
        r, n = f.right, f.normal
        faces = {
            "front": (f.at(sc, d1, zc), n, r, hs, hz),
            "back": (f.at(sc, d0, zc), -n, -r, hs, hz),
            "right": (f.at(s1, dc, zc), r, -n, hd, hz),
            "left": (f.at(s0, dc, zc), -r, n, hd, hz),
            "top": (f.at(sc, dc, z1), UP, r, hs, hd),
            "bottom": (f.at(sc, dc, z0), -UP, r, hs, hd),
        }
        skipped = set(skip) | ({"back"} if d0 <= 0 else set()) | ({"bottom"} if z0 <= 0 else set())
        for name, (c, nrm, u, hu, hv) in faces.items():
            if name not in skipped:
                self.face(kind, c, nrm, u, hu, hv, **params)
        self.solids.append(Solid(f.at(sc, dc, zc), np.stack([r, n, UP]), np.array([hs, hd, hz])))

    def recess(
        self,
        f: Frame,
        s: tuple[float, float],
        z: tuple[float, float],
        depth: float,
        back: str,
        side: str,
        **params: Any,
    ) -> None:
        """The inner faces of an opening of the given depth into the wall."""
        (s0, s1), (z0, z1) = s, z
        sc, zc = (s0 + s1) / 2, (z0 + z1) / 2
        hs, hz, hd = (s1 - s0) / 2, (z1 - z0) / 2, depth / 2
        r, n = f.right, f.normal
        self.face(back, f.at(sc, -depth, zc), n, r, hs, hz, **params)
        self.face(side, f.at(s0, -hd, zc), r, -n, hd, hz)
        self.face(side, f.at(s1, -hd, zc), -r, n, hd, hz)
        self.face(side, f.at(sc, -hd, z1), -UP, r, hs, hd)
        self.face(side, f.at(sc, -hd, z0), UP, r, hs, hd)

    def wall(
        self,
        f: Frame,
        length: float,
        height: float,
        holes: list[tuple[float, float, float, float, float, str]],
        kind: str,
        **params: Any,
    ) -> None:
        """A facade with rectangular openings (s0, s1, z0, z1, depth, back kind)."""
        chart = self.surface(kind, f.at(0, 0, height), f.right, -UP, length, height, **params)
        sb = sorted({0.0, length, *[h[0] for h in holes], *[h[1] for h in holes]})
        zb = sorted({0.0, height, *[h[2] for h in holes], *[h[3] for h in holes]})
        for sa, sz in zip(sb[:-1], sb[1:], strict=True):
            for za, zz in zip(zb[:-1], zb[1:], strict=True):
                sm, zm = (sa + sz) / 2, (za + zz) / 2
                if any(h[0] < sm < h[1] and h[2] < zm < h[3] for h in holes):
                    continue
                self.rect(chart, sa, sz, height - zz, height - za)
        for s0, s1, z0, z1, depth, back in holes:
            self.recess(f, (s0, s1), (z0, z1), depth, back, "reveal", **params)


def _facade_record(name: str, f: Frame, length: float, height: float) -> dict[str, Any]:
    return {
        "name": name,
        "origin": f.origin.tolist(),
        "right": f.right.tolist(),
        "normal": f.normal.tolist(),
        "length": length,
        "height": height,
    }


def _street_block(b: Builder, k: int) -> dict[str, Any]:
    """Block ``k`` >= 1 of the continued street: a facade in the plane y = 0 for x in
    [32 k, 32 (k + 1)] facing +y, the ground in front of it, and street furniture. Its layout is
    drawn from a generator seeded by ``k`` only (not the scene's seed, which draws textures)."""
    rng = np.random.default_rng([7919, k])
    x0, length = BLOCK_LENGTH * k, BLOCK_LENGTH
    f = Frame(
        np.array([x0 + length, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    )
    height = float(rng.choice([9.5, 11.0, 12.5, 14.0, 15.5]))
    street = float(rng.uniform(3.2, 4.0))
    g = b.surface("ground", np.array([x0, GROUND_Y, 0.0]), np.array([1.0, 0, 0]),
                  np.array([0, -1.0, 0]), length, GROUND_Y)  # fmt: skip
    b.rect(g, 0.0, length, 0.0, GROUND_Y)

    # ground floor: shops and doors in bays of random widths, left to right
    holes: list[tuple[float, float, float, float, float, str]] = []
    s = float(rng.uniform(0.6, 1.4))
    while s < length - 2.5:
        kind = str(rng.choice(["shop", "shop", "door", "shutter"]))
        w = (
            float(rng.uniform(2.8, 5.0))
            if kind in ("shop", "shutter")
            else float(rng.uniform(1.4, 2.2))
        )
        if s + w > length - 0.6:
            break
        z0 = 0.0 if kind != "shop" else float(rng.uniform(0.5, 0.9))
        z1 = min(street - 0.4, float(rng.uniform(2.4, 3.0)))
        depth = {"shop": 0.18, "door": 0.55, "shutter": 0.35}[kind]
        holes.append((s, s + w, z0, z1, depth, kind))
        s += w + float(rng.uniform(0.8, 3.5))
    # upper floors: a window grid with its own pitch, size and storey height
    pitch, win_w = float(rng.uniform(2.4, 3.6)), float(rng.uniform(1.0, 1.6))
    storey, win_h = float(rng.uniform(2.8, 3.4)), float(rng.uniform(1.2, 1.8))
    n_win = int((length - 1.0) // pitch)
    margin = (length - (n_win - 1) * pitch - win_w) / 2
    z = street + 0.8
    while z + win_h < height - 0.6:
        holes += [(margin + pitch * j, margin + pitch * j + win_w, z, z + win_h, 0.25, "glass")
                  for j in range(n_win)]  # fmt: skip
        z += storey
    b.wall(f, length, height, holes, "wall", style=str(rng.choice(["brick", "ashlar"])),
           street=street)  # fmt: skip
    b.box(f, (0.0, length), (0.0, float(rng.uniform(0.08, 0.16))), (street, street + 0.2),
          "concrete")  # cornice  # fmt: skip
    b.box(f, (0.0, 0.45), (0.0, 0.3), (0.0, height), "concrete")  # pilaster at the block's end

    # street furniture at free places in front of the facade
    for _ in range(int(rng.integers(3, 7))):
        kind = str(rng.choice(["bench", "bollards", "kiosk", "planter", "lamp", "crates"]))
        s0 = float(rng.uniform(1.0, length - 4.0))
        if kind == "bench":
            b.box(f, (s0, s0 + 2.0), (2.6, 3.1), (0.0, 0.45), "wood")
        elif kind == "bollards":
            for j in range(3):
                b.box(f, (s0 + 1.2 * j, s0 + 1.2 * j + 0.2), (4.0, 4.2), (0.0, 0.9), "metal")
        elif kind == "kiosk":
            b.box(f, (s0, s0 + 2.0), (3.0, 4.2), (0.0, 2.4), "metal")
        elif kind == "planter":
            b.box(f, (s0, s0 + 1.6), (1.8, 3.0), (0.0, 0.7), "concrete")
        elif kind == "lamp":
            b.box(f, (s0, s0 + 0.25), (3.4, 3.65), (0.0, 4.5), "metal", skip=("top",))
            b.box(f, (s0 - 0.2, s0 + 0.45), (3.2, 3.85), (4.5, 4.7), "metal")
        else:
            b.box(f, (s0, s0 + 1.0), (1.2, 2.2), (0.0, 0.9), "wood")
    return _facade_record(f"A{k}", f, length, height)


def build_scene(tpm: float, blocks: int = 1) -> tuple[Builder, list[dict[str, Any]]]:
    """The fixed layout of the street corner, with ``blocks`` - 1 further blocks of street."""
    if blocks < 1:
        raise ValueError(f"blocks must be >= 1, got {blocks}")
    b = Builder(tpm)
    fa = Frame(
        np.array([GROUND_X, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    )
    fb = Frame(np.array([0.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    la, ha, lb, hb = GROUND_X, 12.0, GROUND_Y, 10.0

    # ground: u = +x, v = -y (seen from above, north up)
    g = b.surface(
        "ground",
        np.array([0.0, GROUND_Y, 0.0]),
        np.array([1.0, 0, 0]),
        np.array([0, -1.0, 0]),
        GROUND_X,
        GROUND_Y,
    )
    b.rect(g, 0.0, GROUND_X, 0.0, GROUND_Y)

    # facade A
    holes_a: list[tuple[float, float, float, float, float, str]] = [
        (1.5, 5.5, 0.7, 3.0, 0.18, "shop"),
        (13.0, 17.0, 0.7, 3.0, 0.18, "shop"),
        (24.5, 28.5, 0.7, 3.0, 0.18, "shop"),
        (8.8, 10.8, 0.0, 2.6, 0.6, "door"),
        (20.5, 22.3, 0.0, 2.5, 0.5, "door"),
    ]
    for z0, z1 in ((4.3, 5.9), (7.5, 9.1), (10.4, 11.5)):
        holes_a += [(1.2 + 3.2 * k, 2.6 + 3.2 * k, z0, z1, 0.25, "glass") for k in range(10)]
    b.wall(fa, la, ha, holes_a, "wall", style="brick", street=3.45)
    b.box(fa, (0.0, la), (0.0, 0.12), (3.45, 3.65), "concrete")  # cornice
    b.box(fa, (22.5, 22.9), (0.0, 0.35), (0.0, ha), "concrete")  # pilaster
    b.box(fa, (0.8, 7.2), (0.0, 2.4), (3.1, 3.35), "concrete")  # canopy
    for s0 in (1.0, 3.8, 6.6):
        b.box(fa, (s0, s0 + 0.4), (1.9, 2.3), (0.0, 3.1), "concrete", skip=("top",))
    b.box(fa, (12.5, 17.5), (0.0, 1.0), (3.85, 4.1), "concrete")  # balcony slab
    b.box(fa, (12.5, 17.5), (0.92, 1.0), (4.1, 4.95), "metal", skip=("bottom",))  # parapet
    b.box(fa, (18.3, 20.1), (0.15, 1.25), (0.0, 1.3), "metal")  # dumpster
    b.box(fa, (11.0, 13.0), (2.6, 3.1), (0.0, 0.45), "wood")  # bench
    b.box(fa, (25.5, 27.5), (3.0, 4.3), (0.0, 2.4), "metal")  # kiosk
    for s0 in (14.0, 16.0, 18.0):
        b.box(fa, (s0, s0 + 0.2), (4.0, 4.2), (0.0, 0.9), "metal")  # bollards

    # facade B
    holes_b: list[tuple[float, float, float, float, float, str]] = [
        (2.5, 6.5, 0.7, 2.9, 0.2, "shop"),
        (11.5, 15.5, 0.7, 2.9, 0.2, "shop"),
        (8.0, 10.0, 0.0, 2.7, 0.7, "door"),
        (17.0, 20.0, 0.0, 3.0, 0.35, "shutter"),
    ]
    for z0, z1 in ((4.0, 5.5), (7.0, 8.5)):
        holes_b += [(1.0 + 2.8 * k, 2.3 + 2.8 * k, z0, z1, 0.25, "glass") for k in range(8)]
    b.wall(fb, lb, hb, holes_b, "wall", style="ashlar", street=3.35)
    b.box(fb, (0.0, lb), (0.0, 0.1), (3.35, 3.5), "concrete")  # cornice
    b.box(fb, (7.6, 10.4), (0.0, 0.9), (2.85, 3.05), "metal")  # door canopy
    b.box(fb, (16.0, 16.9), (0.0, 0.45), (0.0, 1.5), "metal")  # electrical cabinet
    b.box(fb, (20.3, 21.3), (1.2, 2.2), (0.0, 0.9), "wood")  # crates
    b.box(fb, (20.5, 21.2), (1.4, 2.1), (0.9, 1.5), "wood", skip=("bottom",))
    b.box(fb, (13.4, 13.65), (3.2, 3.45), (0.0, 4.5), "metal", skip=("top",))  # lamp post
    b.box(fb, (13.2, 13.85), (3.0, 3.65), (4.5, 4.7), "metal")  # lamp head
    b.box(fb, (0.3, 0.45), (0.0, 0.15), (0.0, hb), "metal")  # drain pipe
    b.box(fb, (0.6, 2.4), (0.6, 2.4), (0.0, 0.8), "concrete")  # corner planter

    facades = [_facade_record("A", fa, la, ha), _facade_record("B", fb, lb, hb)]
    facades += [_street_block(b, k) for k in range(1, blocks)]
    return b, facades
