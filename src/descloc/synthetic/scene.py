"""The embedded synthetic scene: a textured street corner, ray cast on the CPU, exact metric truth.

World frame: metres, z up, the ground is the plane z = 0. Facade A lies in the plane y = 0
(x in [0, 32], 12 m tall, facing +y) and facade B in the plane x = 0 (y in [0, 22], 10 m tall,
facing +x); they meet at the origin at a right angle (an inner street corner). The facades have
recessed windows, shop windows and doorways, a cornice, pilasters, a canopy on pillars, a
balcony; boxes (a kiosk, a dumpster, crates, a cabinet, a bench, a planter, a lamp post, bollards)
stand on the ground (x in [0, 32], y in [0, 22]). The layout is fixed; textures, palettes,
trajectory jitter and image noise come from ``SceneOptions.seed``.

Textures are procedural and never tile: multi-octave value noise, per-brick / per-block /
per-slab random colours, speckles, stains, cracks, stroke glyphs, posters and random text.
Lighting (ambient with ambient occlusion plus a sun with cast shadows, Lambertian per face) is
baked once into the texture atlas, so the images and ``scanner.ply`` see the same shading; the
scanner colours are this shaded texture without image noise (what a scanner's colour camera
would record under the same sun). Images are ray cast with open3d's ``RaycastingScene`` with
4 rotated-grid samples per pixel and trilinear mip-mapped bilinear texture lookups, then get a
per-image exposure gain, Gaussian sensor noise and JPEG compression. Depth maps are the z-depth
of the pixel-centre ray (COLMAP convention: the centre of the top-left pixel is (0.5, 0.5)).
"""

from __future__ import annotations

import logging
import math
import os
import string
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import open3d as o3d
import pandas as pd
from numpy.typing import NDArray
from tqdm import tqdm

from descloc.utils.geometry import Pose
from descloc.utils.io import atomic_path, write_csv, write_json

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]
Image = NDArray[np.uint8]

UP = np.array([0.0, 0.0, 1.0])
SUN_DIR = np.array([0.45, 0.75, 0.85]) / np.linalg.norm([0.45, 0.75, 0.85])  # towards the sun
AMBIENT = 0.42  # sky light on an unoccluded surface
SUN = 0.62  # sun light on a surface facing the sun
SKY_HORIZON = np.array([0.86, 0.89, 0.93], dtype=np.float32)
SKY_ZENITH = np.array([0.40, 0.58, 0.88], dtype=np.float32)
PAD = 16  # texels of edge replication around each chart in the atlas (mip-map bleeding)
MIP_LEVELS = 4
# rotated-grid supersampling offsets (pixels) and their spacing for the mip-map level
SS_OFFSETS = ((-0.125, -0.375), (0.375, -0.125), (0.125, 0.375), (-0.375, 0.125))
SS_SPACING = 0.5
GROUND_X, GROUND_Y = 32.0, 22.0
FONTS = (
    cv2.FONT_HERSHEY_SIMPLEX,
    cv2.FONT_HERSHEY_DUPLEX,
    cv2.FONT_HERSHEY_COMPLEX,
    cv2.FONT_HERSHEY_TRIPLEX,
    cv2.FONT_HERSHEY_PLAIN,
    cv2.FONT_HERSHEY_SCRIPT_SIMPLEX,
)
GLYPHS = string.ascii_uppercase + string.digits + string.ascii_lowercase + "#&%@?!+"


@dataclass(kw_only=True)
class SceneOptions:
    """Options of the synthetic scene; the same options give identical files."""

    seed: int = 0  # all randomness (textures, trajectories, noise)
    n_train: int = 72  # train trajectory length
    n_query: int = 18  # query trajectory length
    width: int = 640
    height: int = 480
    focal: float = 525.0  # pixels
    noise_sigma: float = 2.0  # Gaussian sensor noise, grey levels (0..255)
    jpeg_quality: int = 90
    scanner_points: int = 1_000_000  # points in scanner.ply
    texels_per_m: float = 100.0  # texture resolution


def _unit(v: Any) -> Array:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


# --------------------------------------------------------------------------------------------
# Geometry: surfaces (texture charts), quads and solids


@dataclass(frozen=True)
class _Frame:
    """A facade frame: s along the wall (left to right seen from the front), d out of the wall
    along its normal, z up."""

    origin: Array
    right: Array
    normal: Array

    def at(self, s: float, d: float, z: float) -> Array:
        return self.origin + s * self.right + d * self.normal + z * UP


@dataclass
class _Chart:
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
        return _unit(np.cross(self.v, self.u))


@dataclass(frozen=True)
class _Solid:
    """An oriented box; scanner points strictly inside one are hidden surfaces."""

    centre: Array
    axes: Array  # (3, 3) rows: unit axes
    half: Array  # (3,) half extents


class _Builder:
    """Collects charts, textured quads and solids of the scene."""

    def __init__(self, tpm: float) -> None:
        self.tpm = tpm
        self.charts: list[_Chart] = []
        self.quads: list[tuple[int, float, float, float, float]] = []  # chart, a0, a1, b0, b1
        self.solids: list[_Solid] = []

    def surface(
        self, kind: str, tl: Array, u: Array, v: Array, w: float, h: float, **params: Any
    ) -> int:
        tw = max(2, math.ceil(w * self.tpm))
        th = max(2, math.ceil(h * self.tpm))
        self.charts.append(_Chart(kind, tl, _unit(u), _unit(v), w, h, tw, th, dict(params)))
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
        f: _Frame,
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
        self.solids.append(_Solid(f.at(sc, dc, zc), np.stack([r, n, UP]), np.array([hs, hd, hz])))

    def recess(
        self,
        f: _Frame,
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
        f: _Frame,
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


def _build_scene(tpm: float) -> tuple[_Builder, list[dict[str, Any]]]:
    """The fixed layout of the street corner."""
    b = _Builder(tpm)
    fa = _Frame(
        np.array([GROUND_X, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    )
    fb = _Frame(np.array([0.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]))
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

    facades = [
        {
            "name": "A",
            "origin": fa.origin.tolist(),
            "right": fa.right.tolist(),
            "normal": fa.normal.tolist(),
            "length": la,
            "height": ha,
        },
        {
            "name": "B",
            "origin": fb.origin.tolist(),
            "right": fb.right.tolist(),
            "normal": fb.normal.tolist(),
            "length": lb,
            "height": hb,
        },
    ]
    return b, facades


# --------------------------------------------------------------------------------------------
# Procedural textures (RGB uint8 albedo per chart)


def _noise(rng: np.random.Generator, h: int, w: int, cell: float) -> NDArray[np.float32]:
    """Value noise with features of ``cell`` texels, roughly unit variance."""
    cell = max(float(cell), 1.0)
    gh, gw = int(h / cell) + 4, int(w / cell) + 4
    grid = rng.standard_normal((gh, gw)).astype(np.float32)
    if cell == 1.0:
        return grid[:h, :w]
    big = cv2.resize(grid, (int(gw * cell), int(gh * cell)), interpolation=cv2.INTER_CUBIC)
    o = int(cell)
    return big[o : o + h, o : o + w]


def _fbm(
    rng: np.random.Generator, h: int, w: int, tpm: float, octaves: tuple[tuple[float, float], ...]
) -> NDArray[np.float32]:
    """Sum of value noise octaves given as (feature size in metres, amplitude)."""
    out = np.zeros((h, w), np.float32)
    for size, amp in octaves:
        out += amp * _noise(rng, h, w, size * tpm)
    return out


PLASTER_OCTAVES = (
    (0.012, 0.05),
    (0.03, 0.06),
    (0.08, 0.07),
    (0.2, 0.07),
    (0.5, 0.06),
    (1.3, 0.05),
    (3.5, 0.05),
)


def _shade_base(
    rng: np.random.Generator,
    h: int,
    w: int,
    tpm: float,
    base: Any,
    octaves: tuple[tuple[float, float], ...] = PLASTER_OCTAVES,
    chroma: float = 0.012,
) -> NDArray[np.float32]:
    """A base colour modulated by fbm luminance and a little chroma noise, float RGB 0..1."""
    lum = _fbm(rng, h, w, tpm, octaves)
    img = np.asarray(base, np.float32)[None, None, :] * (1.0 + lum[..., None])
    for c in range(3):
        img[..., c] += chroma * _noise(rng, h, w, 0.4 * tpm)
    return img


def _to_u8(img: NDArray[np.float32]) -> Image:
    return np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)


def _rand_colour(rng: np.random.Generator, sat: float = 0.8) -> tuple[int, int, int]:
    hsv = np.uint8(
        [[[rng.integers(0, 180), int(255 * sat * rng.uniform(0.3, 1.0)), rng.integers(40, 256)]]]
    )
    rgb = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0]
    return int(rgb[0]), int(rgb[1]), int(rgb[2])


def _scaled(img: Image, x: int, y: int, factor: float) -> tuple[int, int, int]:
    h, w = img.shape[:2]
    p = img[min(max(y, 0), h - 1), min(max(x, 0), w - 1)].astype(np.float64) * factor
    return tuple(int(c) for c in np.clip(p, 0, 255))  # type: ignore[return-value]


def _count(rng: np.random.Generator, area_m2: float, density: float) -> int:
    return int(rng.poisson(max(area_m2 * density, 0.0)))


def _region(img: Image, rows: tuple[int, int] | None) -> tuple[int, int]:
    if rows is None:
        return 0, img.shape[0]
    return max(0, rows[0]), min(img.shape[0], rows[1])


def _speckles(
    rng: np.random.Generator,
    img: Image,
    tpm: float,
    density: float,
    size_m: tuple[float, float],
    contrast: float,
    rows: tuple[int, int] | None = None,
) -> None:
    """Ellipses tinted from the colour underneath (stains, pits, spots)."""
    y0, y1 = _region(img, rows)
    w = img.shape[1]
    n = _count(rng, (y1 - y0) * w / tpm**2, density)
    if y1 <= y0 or n == 0:
        return
    xs = rng.integers(0, w, n)
    ys = rng.integers(y0, y1, n)
    sizes = np.exp(rng.uniform(np.log(size_m[0]), np.log(size_m[1]), (n, 2))) * tpm / 2
    angles = rng.uniform(0, 180, n)
    factors = np.exp(rng.uniform(-contrast, contrast, n))
    colours = np.clip(img[ys, xs].astype(np.float64) * factors[:, None], 0, 255).astype(int)
    axes = np.maximum(1, np.round(sizes)).astype(int)
    for x, y, (a, bb), ang, col in zip(
        xs.tolist(), ys.tolist(), axes.tolist(), angles.tolist(), colours.tolist(), strict=True
    ):
        cv2.ellipse(img, (x, y), (a, bb), ang, 0, 360, col, -1, cv2.LINE_AA)


def _strokes(
    rng: np.random.Generator,
    img: Image,
    tpm: float,
    density: float,
    size_m: tuple[float, float],
    thick_m: tuple[float, float],
    rows: tuple[int, int] | None = None,
    dark: bool = False,
) -> None:
    """Random polylines: glyph strokes, scribbles or cracks."""
    y0, y1 = _region(img, rows)
    w = img.shape[1]
    n = _count(rng, (y1 - y0) * w / tpm**2, density)
    for _ in range(n if y1 > y0 else 0):
        size = rng.uniform(*size_m) * tpm
        k = int(rng.integers(3, 7))
        c = np.array([rng.integers(0, w), rng.integers(y0, y1)], np.float64)
        pts = (c + np.cumsum(rng.uniform(-0.5, 0.5, (k, 2)) * size, axis=0)).astype(np.int32)
        colour = _scaled(img, int(c[0]), int(c[1]), 0.45) if dark else _rand_colour(rng)
        t = max(1, int(round(rng.uniform(*thick_m) * tpm)))
        cv2.polylines(img, [pts], False, colour, t, cv2.LINE_AA)


def _text(
    rng: np.random.Generator,
    img: Image,
    x: int,
    y: int,
    height_px: float,
    colour: tuple[int, int, int],
    n: int | None = None,
) -> None:
    font = int(FONTS[rng.integers(len(FONTS))])
    k = int(n if n is not None else rng.integers(2, 9))
    s = "".join(GLYPHS[i] for i in rng.integers(0, len(GLYPHS), k))
    scale = max(height_px, 2.0) / 22.0
    thick = max(1, int(round(scale * rng.uniform(1.0, 3.0))))
    cv2.putText(img, s, (x, y), font, scale, colour, thick, cv2.LINE_AA)


def _texts(
    rng: np.random.Generator,
    img: Image,
    tpm: float,
    density: float,
    height_m: tuple[float, float],
    rows: tuple[int, int] | None = None,
) -> None:
    """Random strings (graffiti, signs, stickers) of random fonts, sizes and colours."""
    y0, y1 = _region(img, rows)
    w = img.shape[1]
    n = _count(rng, (y1 - y0) * w / tpm**2, density)
    for _ in range(n if y1 > y0 else 0):
        hp = np.exp(rng.uniform(np.log(height_m[0]), np.log(height_m[1]))) * tpm
        x = int(rng.integers(-int(hp), w))
        y = int(rng.integers(y0, y1))
        _text(rng, img, x, y, hp, _rand_colour(rng))


def _posters(
    rng: np.random.Generator,
    img: Image,
    tpm: float,
    density: float,
    size_m: tuple[float, float],
    rows: tuple[int, int] | None = None,
) -> None:
    """Rectangles (posters, signs, stickers) with a border, shapes and text inside."""
    y0, y1 = _region(img, rows)
    w = img.shape[1]
    n = _count(rng, (y1 - y0) * w / tpm**2, density)
    for _ in range(n if y1 > y0 else 0):
        pw, ph = (rng.uniform(*size_m, 2) * tpm).astype(int) + 2
        x, y = int(rng.integers(-pw // 2, w)), int(rng.integers(y0 - ph // 2, y1))
        cv2.rectangle(img, (x, y), (x + pw, y + ph), _rand_colour(rng), -1)
        cv2.rectangle(
            img, (x, y), (x + pw, y + ph), _rand_colour(rng, 0.3), max(1, int(0.01 * tpm))
        )
        for _ in range(int(rng.integers(1, 4))):
            cx, cy = x + int(rng.integers(0, pw)), y + int(rng.integers(0, ph))
            rad = max(1, int(rng.uniform(0.05, 0.3) * min(pw, ph)))
            cv2.circle(img, (cx, cy), rad, _rand_colour(rng), -1, cv2.LINE_AA)
        for _ in range(int(rng.integers(1, 5))):
            hp = rng.uniform(0.08, 0.3) * ph
            _text(
                rng,
                img,
                x + int(rng.integers(0, max(1, pw // 3))),
                y + int(rng.integers(int(hp), max(int(hp) + 1, ph))),
                hp,
                _rand_colour(rng),
            )


def _blocks(
    rng: np.random.Generator,
    h: int,
    w: int,
    tpm: float,
    row_h: tuple[float, float],
    col_w: tuple[float, float],
    joint_m: float,
    palette: NDArray[np.float32],
    spread: float,
    joint_colour: Any,
    bond: bool,
) -> NDArray[np.float32]:
    """Masonry: rows of blocks with random widths (or a running bond), each its own colour."""
    img = np.empty((h, w, 3), np.float32)
    jt = max(1.0, joint_m * tpm)
    y = 0.0
    row = 0
    xs = np.arange(w, dtype=np.float64)
    while y < h:
        rh = rng.uniform(*row_h) * tpm
        ya, yb = int(round(y)), min(h, int(round(y + rh)))
        if bond:
            bw = col_w[0] * tpm
            edges = np.arange(-(row % 2) * bw / 2 - bw, w + bw, bw)
        else:
            widths = rng.uniform(*col_w, int(w / (col_w[0] * tpm)) + 3) * tpm
            edges = np.concatenate([[-rng.uniform(0, widths[0])], widths]).cumsum()
        col = np.clip(np.searchsorted(edges, xs, side="right") - 1, 0, len(edges) - 1)
        k = len(edges)
        base = palette[rng.integers(0, len(palette), k)]
        colours = base * np.exp(rng.normal(0, spread, (k, 1))).astype(np.float32)
        colours += rng.normal(0, spread / 3, (k, 3)).astype(np.float32)
        if yb > ya:
            img[ya:yb] = colours[col][None, :, :]
            in_joint = (xs - edges[col]) < jt
            img[ya:yb, in_joint] = joint_colour
            img[ya : min(yb, ya + int(round(jt)))] = joint_colour
        y += rh
        row += 1
    return img


def _tex_wall(rng: np.random.Generator, ch: _Chart, tpm: float) -> Image:
    """A facade: masonry at street level, painted plaster above, posters and graffiti."""
    h, w = ch.th, ch.tw
    base = np.array([0.78, 0.70, 0.56]) * rng.uniform(0.85, 1.1, 3)
    img = _shade_base(rng, h, w, tpm, base)
    street = int(round((ch.height_m - ch.params.get("street", 3.4)) * tpm))
    if ch.params.get("style") == "brick":
        pal = np.array(
            [
                [0.62, 0.28, 0.20],
                [0.70, 0.38, 0.26],
                [0.52, 0.26, 0.22],
                [0.75, 0.52, 0.36],
                [0.45, 0.22, 0.18],
            ],
            np.float32,
        )
        mas = _blocks(
            rng,
            h - street,
            w,
            tpm,
            (0.075, 0.075),
            (0.24, 0.24),
            0.012,
            pal,
            0.12,
            (0.70, 0.68, 0.63),
            bond=True,
        )
    else:
        pal = np.array(
            [[0.70, 0.68, 0.62], [0.62, 0.60, 0.56], [0.76, 0.72, 0.62], [0.55, 0.56, 0.58]],
            np.float32,
        )
        mas = _blocks(
            rng,
            h - street,
            w,
            tpm,
            (0.3, 0.5),
            (0.4, 0.9),
            0.012,
            pal,
            0.08,
            (0.45, 0.44, 0.42),
            bond=False,
        )
    mas *= 1.0 + _fbm(rng, h - street, w, tpm, PLASTER_OCTAVES[:5])[..., None]
    img[street:] = mas
    u8 = _to_u8(img)
    _speckles(rng, u8, tpm, 60.0, (0.01, 0.05), 0.35)
    _speckles(rng, u8, tpm, 4.0, (0.06, 0.35), 0.25)
    _strokes(rng, u8, tpm, 0.4, (0.2, 1.0), (0.003, 0.008), dark=True)  # cracks
    _texts(rng, u8, tpm, 0.12, (0.1, 0.4), rows=(0, street))  # signs, upper floors
    _posters(rng, u8, tpm, 0.05, (0.3, 1.0), rows=(0, street))
    low = (street, h)
    _posters(rng, u8, tpm, 0.25, (0.25, 1.0), rows=low)
    _texts(rng, u8, tpm, 1.0, (0.05, 0.5), rows=low)
    _strokes(rng, u8, tpm, 1.0, (0.1, 0.6), (0.01, 0.04), rows=low)
    return u8


def _tex_ground(rng: np.random.Generator, ch: _Chart, tpm: float) -> Image:
    """Paving slabs along the facades, asphalt with markings, stains and cracks beyond."""
    h, w = ch.th, ch.tw
    x = (np.arange(w) + 0.5) / tpm
    y = ch.height_m - (np.arange(h) + 0.5) / tpm
    dist = np.minimum(x[None, :], y[:, None])
    walk = 3.5
    asphalt = _shade_base(
        rng,
        h,
        w,
        tpm,
        (0.30, 0.30, 0.31),
        ((0.01, 0.12), (0.03, 0.08), (0.1, 0.05), (0.5, 0.06), (2.0, 0.08)),
        chroma=0.01,
    )
    slab = 0.5
    ix = np.floor(x / slab).astype(int)
    iy = np.floor(y / slab).astype(int)
    tint = rng.uniform(0.5, 0.72, (iy.max() + 2, ix.max() + 2)).astype(np.float32)
    warm = rng.uniform(-0.04, 0.04, (iy.max() + 2, ix.max() + 2)).astype(np.float32)
    t = tint[iy[:, None], ix[None, :]]
    wm = warm[iy[:, None], ix[None, :]]
    paving = np.stack([t + wm, t, t - wm], axis=-1)
    paving *= 1.0 + _fbm(rng, h, w, tpm, PLASTER_OCTAVES[:5])[..., None]
    jt = 0.012
    joint = ((x % slab) < jt)[None, :] | ((y % slab) < jt)[:, None]
    paving[joint] = (0.35, 0.34, 0.33)
    img = np.where((dist < walk)[..., None], paving, asphalt)
    kerb = (dist >= walk) & (dist < walk + 0.15)
    img[kerb] = np.array([0.75, 0.74, 0.72], np.float32) * (
        1.0 + _noise(rng, h, w, 0.03 * tpm)[kerb, None] * 0.08
    )
    u8 = _to_u8(img)
    _speckles(rng, u8, tpm, 120.0, (0.005, 0.03), 0.5)  # gravel, pits
    _speckles(rng, u8, tpm, 2.0, (0.1, 0.8), 0.35)  # stains, oil
    _strokes(rng, u8, tpm, 0.3, (0.3, 1.5), (0.004, 0.01), dark=True)  # cracks
    # painted markings on the asphalt: lines, arrows, letters, manholes
    for _ in range(_count(rng, w * h / tpm**2, 0.02)):
        cx, cy = int(rng.integers(0, w)), int(rng.integers(0, h))
        if dist[min(cy, h - 1), min(cx, w - 1)] < walk + 0.3:
            continue
        kind = rng.integers(0, 4)
        paint = (235, 235, 225) if rng.random() < 0.7 else (235, 200, 40)
        if kind == 0:
            ln = int(rng.uniform(1.0, 4.0) * tpm)
            ang = rng.uniform(0, np.pi)
            p2 = (int(cx + ln * np.cos(ang)), int(cy + ln * np.sin(ang)))
            cv2.line(u8, (cx, cy), p2, paint, max(1, int(0.12 * tpm)), cv2.LINE_AA)
        elif kind == 1:
            s = rng.uniform(0.5, 1.5) * tpm
            pts = (
                np.array([[0, -1], [0.6, 0], [0.2, 0], [0.2, 1], [-0.2, 1], [-0.2, 0], [-0.6, 0]])
                * s
            )
            ang = rng.uniform(0, 2 * np.pi)
            rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
            cv2.fillPoly(u8, [(pts @ rot.T + (cx, cy)).astype(np.int32)], paint, cv2.LINE_AA)
        elif kind == 2:
            _text(rng, u8, cx, cy, rng.uniform(0.3, 0.9) * tpm, paint, n=int(rng.integers(2, 5)))
        else:
            rad = int(0.3 * tpm)
            cv2.circle(u8, (cx, cy), rad, (60, 60, 62), -1, cv2.LINE_AA)
            for k in range(-rad, rad, max(2, int(0.05 * tpm))):
                cv2.line(u8, (cx - rad, cy + k), (cx + rad, cy + k), (95, 95, 98), 1)
            cv2.circle(u8, (cx, cy), rad, (40, 40, 40), max(1, int(0.03 * tpm)), cv2.LINE_AA)
    _texts(rng, u8, tpm, 0.05, (0.05, 0.2))  # chalk, stencils
    return u8


def _tex_glass(rng: np.random.Generator, ch: _Chart, tpm: float, shop: bool) -> Image:
    """A window: dark glass with sky reflections, a frame and mullions (shops: displays)."""
    h, w = ch.th, ch.tw
    yy = np.linspace(0, 1, h, dtype=np.float32)[:, None, None]
    base = np.array([0.16, 0.22, 0.30], np.float32) + yy * np.array([0.08, 0.08, 0.06], np.float32)
    img = base * (1.0 + _fbm(rng, h, w, tpm, ((0.05, 0.1), (0.3, 0.25), (1.0, 0.3)))[..., None])
    img = np.broadcast_to(img, (h, w, 3)).copy()
    u8 = _to_u8(img)
    if shop:
        _posters(rng, u8, tpm, 3.0, (0.15, 0.6))
        _texts(rng, u8, tpm, 3.0, (0.05, 0.3))
    elif rng.random() < 0.5:  # curtains
        cv2.rectangle(u8, (0, 0), (int(w * rng.uniform(0.2, 0.5)), h), _rand_colour(rng, 0.4), -1)
        _speckles(rng, u8, tpm, 80.0, (0.02, 0.08), 0.3)
    _strokes(rng, u8, tpm, 2.0, (0.1, 0.4), (0.004, 0.01))  # reflections, dirt
    frame = _rand_colour(rng, 0.3)
    t = max(1, int(0.05 * tpm))
    cv2.rectangle(u8, (0, 0), (w - 1, h - 1), frame, 2 * t)
    cv2.line(u8, (w // 2, 0), (w // 2, h), frame, t)
    cv2.line(u8, (0, int(h * rng.uniform(0.25, 0.45))), (w, int(h * 0.35)), frame, t)
    return u8


def _tex_door(rng: np.random.Generator, ch: _Chart, tpm: float, shutter: bool) -> Image:
    """A panelled door or a roller shutter with graffiti."""
    h, w = ch.th, ch.tw
    img = _shade_base(rng, h, w, tpm, np.array(_rand_colour(rng, 0.6)) / 255 * 0.8 + 0.1)
    u8 = _to_u8(img)
    if shutter:
        step = max(2, int(0.08 * tpm))
        for y in range(0, h, step):
            cv2.line(u8, (0, y), (w, y), _scaled(u8, w // 2, y, 0.6), max(1, step // 5))
        _texts(rng, u8, tpm, 4.0, (0.15, 0.8))
        _strokes(rng, u8, tpm, 4.0, (0.2, 0.8), (0.02, 0.05))
    else:
        m = max(2, int(0.12 * tpm))
        for y0, y1 in ((m, h // 2 - m // 2), (h // 2 + m // 2, h - m)):
            cv2.rectangle(
                u8, (m, y0), (w - m, y1), _scaled(u8, w // 2, y0, 0.7), max(1, int(0.02 * tpm))
            )
        cv2.circle(u8, (int(w * 0.85), h // 2), max(1, int(0.04 * tpm)), (200, 190, 120), -1)
        _text(rng, u8, int(w * 0.3), int(h * 0.2), 0.15 * tpm, (230, 230, 230), n=2)
        _speckles(rng, u8, tpm, 30.0, (0.01, 0.06), 0.3)
        _texts(rng, u8, tpm, 3.0, (0.04, 0.15))
    return u8


def _tex_object(rng: np.random.Generator, ch: _Chart, tpm: float) -> Image:
    """Concrete, painted metal, wood or window reveals, with stains, stickers and tags."""
    h, w = ch.th, ch.tw
    if ch.kind == "concrete":
        img = _shade_base(rng, h, w, tpm, np.array([0.66, 0.65, 0.62]) * rng.uniform(0.85, 1.1))
    elif ch.kind == "metal":
        img = _shade_base(
            rng, h, w, tpm, np.array(_rand_colour(rng, 0.7)) / 255 * 0.7 + 0.15, PLASTER_OCTAVES[:5]
        )
    elif ch.kind == "wood":
        img = _blocks(
            rng,
            h,
            w,
            tpm,
            (0.1, 0.16),
            (3.0, 5.0),
            0.01,
            np.array([[0.55, 0.40, 0.25], [0.62, 0.47, 0.30]], np.float32),
            0.1,
            (0.2, 0.15, 0.1),
            bond=False,
        )
        img *= 1.0 + _fbm(rng, h, w, tpm, ((0.01, 0.08), (0.05, 0.06)))[..., None]
    else:  # reveal: plaster of the opening
        img = _shade_base(rng, h, w, tpm, np.array([0.74, 0.70, 0.62]) * rng.uniform(0.85, 1.1))
    u8 = _to_u8(img)
    _speckles(rng, u8, tpm, 60.0, (0.01, 0.05), 0.35)
    _speckles(rng, u8, tpm, 5.0, (0.05, 0.25), 0.3)
    if ch.kind != "reveal":
        _posters(rng, u8, tpm, 0.6, (0.08, 0.4))
        _texts(rng, u8, tpm, 2.0, (0.04, 0.3))
        _strokes(rng, u8, tpm, 1.5, (0.1, 0.5), (0.01, 0.03))
    return u8


def _texture(rng: np.random.Generator, ch: _Chart, tpm: float) -> Image:
    """The albedo of one chart."""
    if ch.kind == "wall":
        return _tex_wall(rng, ch, tpm)
    if ch.kind == "ground":
        return _tex_ground(rng, ch, tpm)
    if ch.kind in ("glass", "shop"):
        return _tex_glass(rng, ch, tpm, shop=ch.kind == "shop")
    if ch.kind in ("door", "shutter"):
        return _tex_door(rng, ch, tpm, shutter=ch.kind == "shutter")
    return _tex_object(rng, ch, tpm)


# --------------------------------------------------------------------------------------------
# Mesh, lighting, atlas


@dataclass
class _Scene:
    """The assembled scene: triangles, per-corner atlas coordinates and the shaded atlas."""

    vertices: NDArray[np.float32]  # (V, 3)
    triangles: NDArray[np.int32]  # (T, 3)
    tri_uv: NDArray[np.float32]  # (T, 3, 2) level-0 atlas texel coordinates (x, y)
    tri_normal: NDArray[np.float32]  # (T, 3)
    atlas: list[Image]  # mip levels of the shaded atlas, RGB
    solids: list[_Solid]
    facades: list[dict[str, Any]]
    raycaster: o3d.t.geometry.RaycastingScene


def _pack(charts: list[_Chart]) -> tuple[int, int]:
    """Shelf-pack the charts (with padding) into an atlas; returns its (width, height)."""
    align = 2 ** (MIP_LEVELS - 1)

    def up(n: int) -> int:
        return -(-n // align) * align

    widest = max(up(c.tw + 2 * PAD) for c in charts)
    area = sum(up(c.tw + 2 * PAD) * up(c.th + 2 * PAD) for c in charts)
    aw = max(widest, up(int(math.sqrt(area) * 1.15)))
    x = y = shelf = 0
    for i in sorted(range(len(charts)), key=lambda k: (-charts[k].th, k)):
        c = charts[i]
        sw, sh = up(c.tw + 2 * PAD), up(c.th + 2 * PAD)
        if x + sw > aw:
            x, y, shelf = 0, y + shelf, 0
        c.ox, c.oy = x + PAD, y + PAD
        x += sw
        shelf = max(shelf, sh)
    ah = up(y + shelf)
    if max(aw, ah) >= 32767:  # cv2.remap limit
        raise ValueError(f"Texture atlas {aw}x{ah} too large: lower texels_per_m")
    return aw, ah


def _mesh_arrays(
    b: _Builder,
) -> tuple[NDArray[np.float32], NDArray[np.int32], NDArray[np.float32], NDArray[np.float32]]:
    verts, uvs, normals = [], [], []
    for ci, a0, a1, b0, b1 in b.quads:
        c = b.charts[ci]
        corners_ab = [(a0, b0), (a0, b1), (a1, b1), (a1, b0)]  # TL, BL, BR, TR
        for a, bb in corners_ab:
            verts.append(c.tl + a * c.u + bb * c.v)
            uvs.append((c.ox + a * c.tw / c.width_m - 0.5, c.oy + bb * c.th / c.height_m - 0.5))
        normals.append(c.normal)
    v = np.asarray(verts, np.float32)
    uv = np.asarray(uvs, np.float32).reshape(-1, 4, 2)
    q = np.arange(len(b.quads), dtype=np.int32)[:, None] * 4
    tris = np.concatenate([q + [0, 1, 2], q + [0, 2, 3]], axis=1).reshape(-1, 3)
    tri_uv = np.stack([uv[:, [0, 1, 2]], uv[:, [0, 2, 3]]], axis=1).reshape(-1, 3, 2)
    tri_n = np.repeat(np.asarray(normals, np.float32), 2, axis=0)
    return v, tris.astype(np.int32), tri_uv, tri_n


def _hemisphere(rng: np.random.Generator, n: int, k: int, normal: Array) -> NDArray[np.float32]:
    """(n, k, 3) cosine-weighted directions around ``normal``, flipped above the horizon for
    surfaces that do not face down (so the ground does not count as occluding the sky)."""
    r1, r2 = rng.random((n, k)), rng.random((n, k))
    r1 = (r1 + np.arange(k)[None, :]) / k  # stratified in the polar angle
    rad, phi = np.sqrt(r1), 2 * np.pi * r2
    local = np.stack([rad * np.cos(phi), rad * np.sin(phi), np.sqrt(1 - r1)], axis=-1)
    t1 = _unit(np.cross(normal, [0.3, 0.5, 0.8] if abs(normal[2]) < 0.9 else [1.0, 0, 0]))
    t2 = np.cross(normal, t1)
    d = local @ np.stack([t1, t2, normal])
    if normal[2] > -0.5:
        d[..., 2] = np.abs(d[..., 2])
    return d.astype(np.float32)


def _lightmap(
    rng: np.random.Generator, ch: _Chart, scene: o3d.t.geometry.RaycastingScene, tpm: float
) -> NDArray[np.float32]:
    """Ambient (with ambient occlusion) plus sun (Lambertian, cast shadows) per texel."""
    n = ch.normal

    def grid(step_m: float) -> tuple[NDArray[np.float32], tuple[int, int]]:
        gw = max(2, math.ceil(ch.width_m / step_m))
        gh = max(2, math.ceil(ch.height_m / step_m))
        a = (np.arange(gw) + 0.5) * ch.width_m / gw
        bb = (np.arange(gh) + 0.5) * ch.height_m / gh
        p = ch.tl + a[None, :, None] * ch.u + bb[:, None, None] * ch.v + 0.004 * n
        return p.reshape(-1, 3).astype(np.float32), (gh, gw)

    def resize(m: NDArray[np.float32]) -> NDArray[np.float32]:
        return cv2.resize(m, (ch.tw, ch.th), interpolation=cv2.INTER_LINEAR)

    cos_sun = float(n @ SUN_DIR)
    if cos_sun > 0:
        p, shape = grid(max(0.02, 1.5 / tpm))
        rays = np.concatenate([p, np.broadcast_to(SUN_DIR.astype(np.float32), p.shape)], 1)
        occ = scene.test_occlusions(o3d.core.Tensor(rays)).numpy()
        sun = resize((~occ).astype(np.float32).reshape(shape)) * (SUN * cos_sun)
    else:
        sun = np.zeros((ch.th, ch.tw), np.float32)
    k = 16
    p, shape = grid(0.08)
    d = _hemisphere(rng, len(p), k, n)
    rays = np.concatenate([np.broadcast_to(p[:, None, :], d.shape), d], -1).reshape(-1, 6)
    occ = scene.test_occlusions(o3d.core.Tensor(rays), tfar=4.0).numpy().reshape(-1, k)
    ao = 1.0 - occ.mean(axis=1).reshape(shape).astype(np.float32)
    ao = cv2.GaussianBlur(ao, (3, 3), 0)
    return resize(AMBIENT * (0.45 + 0.55 * ao)) + sun


def _assemble(options: SceneOptions) -> _Scene:
    """Build the mesh, generate and light the textures, pack them into a mip-mapped atlas."""
    tpm = float(options.texels_per_m)
    b, facades = _build_scene(tpm)
    aw, ah = _pack(b.charts)
    v, tris, tri_uv, tri_n = _mesh_arrays(b)
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(tris.astype(np.uint32)))
    t0 = time.perf_counter()
    atlas = np.zeros((ah, aw, 3), np.uint8)
    for i, ch in enumerate(tqdm(b.charts, desc="textures", unit="chart", leave=False)):
        rng = np.random.default_rng([options.seed, 1, i])
        albedo = _texture(rng, ch, tpm).astype(np.float32)
        light = _lightmap(np.random.default_rng([options.seed, 2, i]), ch, rc, tpm)
        shaded = np.clip(albedo * light[..., None] + 0.5, 0, 255).astype(np.uint8)
        padded = cv2.copyMakeBorder(shaded, PAD, PAD, PAD, PAD, cv2.BORDER_REPLICATE)
        atlas[ch.oy - PAD : ch.oy + ch.th + PAD, ch.ox - PAD : ch.ox + ch.tw + PAD] = padded
    levels = [atlas]
    for _ in range(MIP_LEVELS - 1):
        levels.append(cv2.pyrDown(levels[-1]))
    logger.info(
        "scene: %d charts, %d triangles, atlas %dx%d, textures+lighting %.1f s",
        len(b.charts),
        len(tris),
        aw,
        ah,
        time.perf_counter() - t0,
    )
    return _Scene(v, tris, tri_uv, tri_n, levels, b.solids, facades, rc)


# --------------------------------------------------------------------------------------------
# Sampling and rendering


def _bilinear(img: Image, x: NDArray[np.float32], y: NDArray[np.float32]) -> NDArray[np.float32]:
    """Bilinear lookup at (N,) texel coordinates (texel centres at integers), (N, 3) float."""
    n = len(x)
    cols = 1024
    rows = -(-n // cols)
    mx = np.zeros(rows * cols, np.float32)
    my = np.zeros(rows * cols, np.float32)
    mx[:n], my[:n] = x, y
    out = cv2.remap(
        img,
        mx.reshape(rows, cols),
        my.reshape(rows, cols),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return out.reshape(-1, 3)[:n].astype(np.float32)


def _trilinear(
    levels: list[Image], x: NDArray[np.float32], y: NDArray[np.float32], lod: NDArray[np.float32]
) -> NDArray[np.float32]:
    """Mip-mapped lookup: bilinear in the two levels around ``lod``, blended linearly."""
    lod = np.clip(lod, 0.0, len(levels) - 1.0)
    out = np.zeros((len(x), 3), np.float32)
    for lv, img in enumerate(levels):
        wt = np.maximum(0.0, 1.0 - np.abs(lod - lv)).astype(np.float32)
        m = np.flatnonzero(wt)
        s = np.float32(2.0**-lv)
        if len(m) > len(x) // 2:
            out += wt[:, None] * _bilinear(img, x * s, y * s)
        elif len(m):
            out[m] += wt[m, None] * _bilinear(img, x[m] * s, y[m] * s)
    return out


def _sky(d: NDArray[np.float32]) -> NDArray[np.float32]:
    el = np.clip(d[:, 2] / np.linalg.norm(d, axis=1), 0.0, 1.0)[:, None] ** 0.6
    return (SKY_HORIZON + (SKY_ZENITH - SKY_HORIZON) * el) * 255.0


def _render(
    scene: _Scene, pose: Pose, options: SceneOptions
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Noise-free RGB (H, W, 3) in 0..255 and z-depth (H, W) in metres (0 = no hit)."""
    w, h, f = options.width, options.height, float(options.focal)
    cx, cy = w / 2.0, h / 2.0
    offsets = ((0.0, 0.0), *SS_OFFSETS)
    u = np.arange(w, dtype=np.float32) + 0.5
    v = np.arange(h, dtype=np.float32) + 0.5
    R = pose.R.astype(np.float32)  # rows: camera axes in world coordinates
    rays = np.empty((len(offsets), h, w, 6), np.float32)
    rays[..., :3] = pose.center.astype(np.float32)
    for k, (ox, oy) in enumerate(offsets):
        xs = ((u + ox - cx) / f)[None, :, None]
        ys = ((v + oy - cy) / f)[:, None, None]
        rays[k, ..., 3:] = xs * R[0] + ys * R[1] + R[2]  # camera-z 1: t_hit is the z-depth
    rays = rays.reshape(len(offsets), h * w, 6)
    d = rays[..., 3:]
    hit = scene.raycaster.cast_rays(o3d.core.Tensor(rays))
    t = hit["t_hit"].numpy()
    depth = np.where(np.isfinite(t[0]), t[0], 0.0).reshape(h, w).astype(np.float32)

    t = t[1:].reshape(-1)
    dd = d[1:].reshape(-1, 3)
    ok = np.isfinite(t)
    colour = np.empty((len(t), 3), np.float32)
    colour[~ok] = _sky(dd[~ok])
    tri = hit["primitive_ids"].numpy()[1:].reshape(-1)[ok].astype(np.int64)
    bary = hit["primitive_uvs"].numpy()[1:].reshape(-1, 2)[ok]
    uv0 = scene.tri_uv[:, 0]
    e1 = scene.tri_uv[:, 1] - uv0
    e2 = scene.tri_uv[:, 2] - uv0
    sx = uv0[tri, 0] + bary[:, 0] * e1[tri, 0] + bary[:, 1] * e2[tri, 0]
    sy = uv0[tri, 1] + bary[:, 0] * e1[tri, 1] + bary[:, 1] * e2[tri, 1]
    dok = dd[ok]
    dn = np.sqrt(np.einsum("ij,ij->i", dok, dok))
    cos = np.abs(np.einsum("ij,ij->i", dok, scene.tri_normal[tri])) / dn
    footprint = (
        (options.texels_per_m * SS_SPACING / f) * t[ok] * dn / np.sqrt(np.maximum(cos, 0.02))
    )
    lod = np.log2(np.maximum(footprint, 1e-6)).astype(np.float32)
    colour[ok] = _trilinear(scene.atlas, sx, sy, lod)
    rgb = colour.reshape(len(SS_OFFSETS), h, w, 3).mean(axis=0)
    return rgb, depth


# --------------------------------------------------------------------------------------------
# Trajectories


def _corner_path(
    frac: float, d: float, r: float, x_end: float, y_end: float
) -> tuple[Array, Array]:
    """A point at ``frac`` of the path at offset d from facade A (from x = x_end towards the
    corner), round the corner on an arc of radius r, then at offset d from facade B up to
    y = y_end; returns the (x, y) position and the horizontal direction towards the walls."""
    l1 = x_end - (d + r)
    la = np.pi * r / 2
    l2 = y_end - (d + r)
    s = frac * (l1 + la + l2)
    if s < l1:
        return np.array([x_end - s, d]), np.array([0.0, -1.0])
    if s < l1 + la:
        phi = -np.pi / 2 - (s - l1) / r
        direction = np.array([np.cos(phi), np.sin(phi)])
        return np.array([d + r, d + r]) + r * direction, direction
    return np.array([d, d + r + (s - l1 - la)]), np.array([-1.0, 0.0])


def _look(center: Array, yaw_dir: Array, pitch: float) -> Pose:
    """World-to-camera pose looking along a horizontal direction, pitched up by ``pitch``."""
    fwd = np.array([np.cos(pitch) * yaw_dir[0], np.cos(pitch) * yaw_dir[1], np.sin(pitch)])
    right = _unit(np.cross(fwd, UP))
    down = np.cross(fwd, right)
    return Pose.from_center(np.stack([right, down, fwd]), center)


def _rotate(v: Array, angle: float) -> Array:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _trajectory(rng: np.random.Generator, n: int, query: bool) -> list[Pose]:
    """Train: 8 m from the facades at 1.6 m, looking at them. Query: from 6.5 m to 11 m away,
    from 2.6 m down to 1.1 m high, turned 10 degrees towards the direction of travel."""
    poses = []
    for i in range(n):
        frac = (i + 0.5) / n
        if query:
            d, r, z = 6.5 + 4.5 * frac, 3.0, 2.6 - 1.5 * frac
            xy, look = _corner_path(frac, d, r, 24.0, 16.5)
            yaw, pitch = np.radians(-10.0), np.radians(9.0)
        else:
            d, r, z = 8.0, 4.0, 1.6
            xy, look = _corner_path(frac, d, r, 26.0, 17.0)
            yaw, pitch = 0.0, np.radians(5.0)
        yaw += np.radians(rng.normal(0, 2.0))
        pitch += np.radians(rng.normal(0, 1.5))
        pos = np.array([xy[0], xy[1], z]) + rng.normal(0, [0.1, 0.1, 0.05])
        poses.append(_look(pos, _rotate(look, yaw), pitch))
    return poses


# --------------------------------------------------------------------------------------------
# Output


def _tmp_like(path: Path) -> Path:
    return path.with_name(f".{path.stem}.tmp{path.suffix}")


def _write_bytes(path: Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def _write_point_cloud(path: Path, points: NDArray[np.float32], colours: Image) -> None:
    pc = o3d.t.geometry.PointCloud()
    pc.point.positions = o3d.core.Tensor(np.ascontiguousarray(points, np.float32))
    pc.point.colors = o3d.core.Tensor(np.ascontiguousarray(colours, np.uint8))
    tmp = _tmp_like(path)
    if not o3d.t.io.write_point_cloud(str(tmp), pc):
        raise OSError(f"Could not write {path}")
    os.replace(tmp, path)


def _write_mesh(path: Path, scene: _Scene) -> None:
    mesh = o3d.t.geometry.TriangleMesh()
    mesh.vertex.positions = o3d.core.Tensor(scene.vertices)
    mesh.vertex.normals = o3d.core.Tensor(np.repeat(scene.tri_normal[::2], 4, axis=0))
    mesh.triangle.indices = o3d.core.Tensor(scene.triangles)
    tmp = _tmp_like(path)
    if not o3d.t.io.write_triangle_mesh(str(tmp), mesh):
        raise OSError(f"Could not write {path}")
    os.replace(tmp, path)


def _sample_scanner(
    scene: _Scene, n: int, rng: np.random.Generator
) -> tuple[NDArray[np.float32], Image]:
    """Area-weighted uniform points on the visible surfaces with the shaded texture colour."""
    v = scene.vertices.astype(np.float64)[scene.triangles]
    area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    pts_all, col_all, have = [], [], 0
    while have < n:
        m = int((n - have) * 1.1) + 1000
        tri = rng.choice(len(area), size=m, p=area / area.sum())
        r1, r2 = np.sqrt(rng.random(m))[:, None], rng.random(m)[:, None]
        w0, w1, w2 = 1 - r1, r1 * (1 - r2), r1 * r2
        p = w0 * v[tri, 0] + w1 * v[tri, 1] + w2 * v[tri, 2]
        keep = np.ones(m, bool)
        probe = p + 0.002 * scene.tri_normal[tri]
        for s in scene.solids:
            local = np.abs((probe - s.centre) @ s.axes.T)
            keep &= ~np.all(local < s.half - 1e-4, axis=1)
        uv = scene.tri_uv[tri]
        st = w0 * uv[:, 0] + w1 * uv[:, 1] + w2 * uv[:, 2]
        col = _bilinear(
            scene.atlas[0], st[keep, 0].astype(np.float32), st[keep, 1].astype(np.float32)
        )
        pts_all.append(p[keep])
        col_all.append(col)
        have += int(keep.sum())
    pts = np.concatenate(pts_all)[:n].astype(np.float32)
    cols = np.clip(np.concatenate(col_all)[:n] + 0.5, 0, 255).astype(np.uint8)
    return pts, cols


def _check(options: SceneOptions) -> None:
    """Reject options the generator cannot honour."""
    problems = []
    if options.seed < 0:
        problems.append("seed must be >= 0")
    if options.n_train < 1 or options.n_query < 0:
        problems.append("need n_train >= 1 and n_query >= 0")
    if options.width < 2 or options.height < 2 or options.focal <= 0:
        problems.append("need width, height >= 2 and focal > 0")
    if options.noise_sigma < 0 or not 1 <= options.jpeg_quality <= 100:
        problems.append("need noise_sigma >= 0 and jpeg_quality in 1..100")
    if options.scanner_points < 1 or options.texels_per_m <= 0:
        problems.append("need scanner_points >= 1 and texels_per_m > 0")
    if problems:
        raise ValueError(f"Invalid SceneOptions ({'; '.join(problems)}): {options}")


def generate_scene(out_dir: Path, options: SceneOptions) -> Path:
    """Render the synthetic street corner into ``out_dir``; returns ``out_dir``."""
    _check(options)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    scene = _assemble(options)
    _write_mesh(out / "mesh.ply", scene)
    pts, cols = _sample_scanner(
        scene, options.scanner_points, np.random.default_rng([options.seed, 3])
    )
    _write_point_cloud(out / "scanner.ply", pts, cols)

    jobs = [
        ("train", p)
        for p in _trajectory(np.random.default_rng([options.seed, 4]), options.n_train, query=False)
    ]
    jobs += [
        ("query", p)
        for p in _trajectory(np.random.default_rng([options.seed, 5]), options.n_query, query=True)
    ]
    rows = []
    counters = {"train": 0, "query": 0}
    hit_fractions = []
    for k, (split, pose) in enumerate(tqdm(jobs, desc="rendering", unit="image")):
        idx = counters[split]
        counters[split] += 1
        name = f"{split}/{idx:04d}.jpg"
        rgb, depth = _render(scene, pose, options)
        rng = np.random.default_rng([options.seed, 6, k])
        img = rgb * float(np.exp(rng.normal(0.0, 0.03)))
        img += rng.normal(0.0, options.noise_sigma, img.shape).astype(np.float32)
        u8 = np.clip(img + 0.5, 0, 255).astype(np.uint8)
        ok, jpg = cv2.imencode(
            ".jpg",
            cv2.cvtColor(u8, cv2.COLOR_RGB2BGR),
            [cv2.IMWRITE_JPEG_QUALITY, int(options.jpeg_quality)],
        )
        if not ok:
            raise OSError(f"JPEG encoding failed for {name}")
        _write_bytes(out / "images" / name, jpg.tobytes())
        mm = np.where(depth > 0, np.clip(np.round(depth * 1000.0), 1, 65535), 0).astype(np.uint16)
        ok, png = cv2.imencode(".png", mm)
        if not ok:
            raise OSError(f"PNG encoding failed for {name}")
        _write_bytes(out / "depth" / f"{split}/{idx:04d}.png", png.tobytes())
        hit_fractions.append(float((depth > 0).mean()))
        rows.append({"image": name, "split": split, **pose.as_row()})
    write_csv(out / "poses.csv", pd.DataFrame(rows))
    if hit_fractions and min(hit_fractions) < 0.6:
        logger.warning(
            "synthetic scene: an image sees the scene in only %.0f%% of its pixels",
            100 * min(hit_fractions),
        )

    w, h = options.width, options.height
    meta = {
        "name": "synthetic street corner",
        "units": "m",
        "width": w,
        "height": h,
        "fx": float(options.focal),
        "fy": float(options.focal),
        "cx": w / 2.0,
        "cy": h / 2.0,
        "camera_model": "PINHOLE",
        "pixel_convention": "COLMAP: centre of the top-left pixel is (0.5, 0.5)",
        "pose_convention": "world-to-camera x_cam = R x_world + t, quaternion w first",
        "depth": {
            "type": "z-depth along the optical axis",
            "format": "uint16 PNG",
            "scale_m": 0.001,
            "no_hit": 0,
        },
        "world_frame": "metres, z up, ground plane z = 0",
        "seed": options.seed,
        "options": asdict(options),
        "extent": {
            "min": scene.vertices.min(axis=0).astype(float).tolist(),
            "max": scene.vertices.max(axis=0).astype(float).tolist(),
        },
        "facades": scene.facades,
        "sun_direction": SUN_DIR.tolist(),
        "scanner_colours": "shaded texture (ambient occlusion, sun, cast shadows), no noise",
        "counts": {
            "train": counters["train"],
            "query": counters["query"],
            "images": len(rows),
            "scanner_points": len(pts),
            "triangles": len(scene.triangles),
        },
        "min_hit_fraction": min(hit_fractions) if hit_fractions else None,
    }
    write_json(out / "scene.json", meta)
    logger.info(
        "synthetic scene: %d images, %d scanner points -> %s (%.1f s)",
        len(rows),
        len(pts),
        out,
        time.perf_counter() - t0,
    )
    return out
