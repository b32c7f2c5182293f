"""Procedural texture primitives: value noise, fbm, masonry, speckles, strokes, text, posters.

Textures are procedural and never tile: multi-octave value noise, per-brick / per-block /
per-slab random colours, speckles, stains, cracks, stroke glyphs, posters and random text.
Sizes are given in metres and densities per square metre, scaled by ``tpm`` (texels per
metre); all randomness comes from the ``rng`` passed in. Float images are RGB in 0..1,
:func:`to_u8` turns them into the RGB uint8 images the marks are drawn on (in place).
"""

from __future__ import annotations

import string
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

Image = NDArray[np.uint8]

FONTS = (
    cv2.FONT_HERSHEY_SIMPLEX,
    cv2.FONT_HERSHEY_DUPLEX,
    cv2.FONT_HERSHEY_COMPLEX,
    cv2.FONT_HERSHEY_TRIPLEX,
    cv2.FONT_HERSHEY_PLAIN,
    cv2.FONT_HERSHEY_SCRIPT_SIMPLEX,
)
GLYPHS = string.ascii_uppercase + string.digits + string.ascii_lowercase + "#&%@?!+"


def noise(rng: np.random.Generator, h: int, w: int, cell: float) -> NDArray[np.float32]:
    """Value noise with features of ``cell`` texels, roughly unit variance."""
    cell = max(float(cell), 1.0)
    gh, gw = int(h / cell) + 4, int(w / cell) + 4
    grid = rng.standard_normal((gh, gw)).astype(np.float32)
    if cell == 1.0:
        return grid[:h, :w]
    big = cv2.resize(grid, (int(gw * cell), int(gh * cell)), interpolation=cv2.INTER_CUBIC)
    o = int(cell)
    return big[o : o + h, o : o + w]


def fbm(
    rng: np.random.Generator, h: int, w: int, tpm: float, octaves: tuple[tuple[float, float], ...]
) -> NDArray[np.float32]:
    """Sum of value noise octaves given as (feature size in metres, amplitude)."""
    out = np.zeros((h, w), np.float32)
    for size, amp in octaves:
        out += amp * noise(rng, h, w, size * tpm)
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


def shade_base(
    rng: np.random.Generator,
    h: int,
    w: int,
    tpm: float,
    base: Any,
    octaves: tuple[tuple[float, float], ...] = PLASTER_OCTAVES,
    chroma: float = 0.012,
) -> NDArray[np.float32]:
    """A base colour modulated by fbm luminance and a little chroma noise, float RGB 0..1."""
    lum = fbm(rng, h, w, tpm, octaves)
    img = np.asarray(base, np.float32)[None, None, :] * (1.0 + lum[..., None])
    for c in range(3):
        img[..., c] += chroma * noise(rng, h, w, 0.4 * tpm)
    return img


def to_u8(img: NDArray[np.float32]) -> Image:
    return np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)


def rand_colour(rng: np.random.Generator, sat: float = 0.8) -> tuple[int, int, int]:
    hsv = np.uint8(
        [[[rng.integers(0, 180), int(255 * sat * rng.uniform(0.3, 1.0)), rng.integers(40, 256)]]]
    )
    rgb = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0]
    return int(rgb[0]), int(rgb[1]), int(rgb[2])


def scaled(img: Image, x: int, y: int, factor: float) -> tuple[int, int, int]:
    h, w = img.shape[:2]
    p = img[min(max(y, 0), h - 1), min(max(x, 0), w - 1)].astype(np.float64) * factor
    return tuple(int(c) for c in np.clip(p, 0, 255))  # type: ignore[return-value]


def poisson_count(rng: np.random.Generator, area_m2: float, density: float) -> int:
    return int(rng.poisson(max(area_m2 * density, 0.0)))


def _region(img: Image, rows: tuple[int, int] | None) -> tuple[int, int]:
    if rows is None:
        return 0, img.shape[0]
    return max(0, rows[0]), min(img.shape[0], rows[1])


def _scatter(
    rng: np.random.Generator,
    img: Image,
    tpm: float,
    density: float,
    rows: tuple[int, int] | None,
) -> tuple[int, int, int, int]:
    """The rows y0..y1 of ``img`` to scatter in (:func:`_region`), its width and how many
    items (Poisson, ``density`` per square metre; 0 where the region is empty)."""
    y0, y1 = _region(img, rows)
    w = img.shape[1]
    n = poisson_count(rng, (y1 - y0) * w / tpm**2, density)
    return y0, y1, w, (n if y1 > y0 else 0)


def speckles(
    rng: np.random.Generator,
    img: Image,
    tpm: float,
    density: float,
    size_m: tuple[float, float],
    contrast: float,
    rows: tuple[int, int] | None = None,
) -> None:
    """Ellipses tinted from the colour underneath (stains, pits, spots)."""
    y0, y1, w, n = _scatter(rng, img, tpm, density, rows)
    if n == 0:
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


def strokes(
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
    y0, y1, w, n = _scatter(rng, img, tpm, density, rows)
    for _ in range(n):
        size = rng.uniform(*size_m) * tpm
        k = int(rng.integers(3, 7))
        c = np.array([rng.integers(0, w), rng.integers(y0, y1)], np.float64)
        pts = (c + np.cumsum(rng.uniform(-0.5, 0.5, (k, 2)) * size, axis=0)).astype(np.int32)
        colour = scaled(img, int(c[0]), int(c[1]), 0.45) if dark else rand_colour(rng)
        t = max(1, int(round(rng.uniform(*thick_m) * tpm)))
        cv2.polylines(img, [pts], False, colour, t, cv2.LINE_AA)


def text(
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


def texts(
    rng: np.random.Generator,
    img: Image,
    tpm: float,
    density: float,
    height_m: tuple[float, float],
    rows: tuple[int, int] | None = None,
) -> None:
    """Random strings (graffiti, signs, stickers) of random fonts, sizes and colours."""
    y0, y1, w, n = _scatter(rng, img, tpm, density, rows)
    for _ in range(n):
        hp = np.exp(rng.uniform(np.log(height_m[0]), np.log(height_m[1]))) * tpm
        x = int(rng.integers(-int(hp), w))
        y = int(rng.integers(y0, y1))
        text(rng, img, x, y, hp, rand_colour(rng))


def posters(
    rng: np.random.Generator,
    img: Image,
    tpm: float,
    density: float,
    size_m: tuple[float, float],
    rows: tuple[int, int] | None = None,
) -> None:
    """Rectangles (posters, signs, stickers) with a border, shapes and text inside."""
    y0, y1, w, n = _scatter(rng, img, tpm, density, rows)
    for _ in range(n):
        pw, ph = (rng.uniform(*size_m, 2) * tpm).astype(int) + 2
        x, y = int(rng.integers(-pw // 2, w)), int(rng.integers(y0 - ph // 2, y1))
        cv2.rectangle(img, (x, y), (x + pw, y + ph), rand_colour(rng), -1)
        cv2.rectangle(img, (x, y), (x + pw, y + ph), rand_colour(rng, 0.3), max(1, int(0.01 * tpm)))
        for _ in range(int(rng.integers(1, 4))):
            cx, cy = x + int(rng.integers(0, pw)), y + int(rng.integers(0, ph))
            rad = max(1, int(rng.uniform(0.05, 0.3) * min(pw, ph)))
            cv2.circle(img, (cx, cy), rad, rand_colour(rng), -1, cv2.LINE_AA)
        for _ in range(int(rng.integers(1, 5))):
            hp = rng.uniform(0.08, 0.3) * ph
            text(
                rng,
                img,
                x + int(rng.integers(0, max(1, pw // 3))),
                y + int(rng.integers(int(hp), max(int(hp) + 1, ph))),
                hp,
                rand_colour(rng),
            )


def blocks(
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
