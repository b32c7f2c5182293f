"""The albedo of each kind of chart, built from :mod:`descloc.synthetic.textures`.

Facades get masonry (brick or ashlar) at street level and painted plaster above; the ground
gets paving slabs along the facades and asphalt with painted markings beyond; windows, shop
windows, doors, shutters, concrete, painted metal, wood and window reveals each have their own
recipe of noise, marks and text. :func:`texture` returns a chart's RGB uint8 (th, tw, 3).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from descloc.synthetic.layout import Chart
from descloc.synthetic.textures import (
    PLASTER_OCTAVES,
    blocks,
    fbm,
    noise,
    poisson_count,
    posters,
    rand_colour,
    scaled,
    shade_base,
    speckles,
    strokes,
    text,
    texts,
    to_u8,
)

Image = NDArray[np.uint8]
BRICK_PALETTE = np.array(
    [[0.62, 0.28, 0.20], [0.70, 0.38, 0.26], [0.52, 0.26, 0.22], [0.75, 0.52, 0.36],
     [0.45, 0.22, 0.18]],
    np.float32,
)  # fmt: skip
STONE_PALETTE = np.array(
    [[0.70, 0.68, 0.62], [0.62, 0.60, 0.56], [0.76, 0.72, 0.62], [0.55, 0.56, 0.58]], np.float32
)


def _tex_wall(rng: np.random.Generator, ch: Chart, tpm: float) -> Image:
    """A facade: masonry at street level, painted plaster above, posters and graffiti."""
    h, w = ch.th, ch.tw
    base = np.array([0.78, 0.70, 0.56]) * rng.uniform(0.85, 1.1, 3)
    img = shade_base(rng, h, w, tpm, base)
    street = int(round((ch.height_m - ch.params.get("street", 3.4)) * tpm))
    # masonry, brick (bonded) or stone: row height and column width ranges (m), palette,
    # colour spread, joint colour; joints of 12 mm
    brick = ch.params.get("style") == "brick"
    if brick:
        masonry = ((0.075, 0.075), (0.24, 0.24), BRICK_PALETTE, 0.12, (0.70, 0.68, 0.63))
    else:
        masonry = ((0.3, 0.5), (0.4, 0.9), STONE_PALETTE, 0.08, (0.45, 0.44, 0.42))
    row_h, col_w, palette, spread, joint_colour = masonry
    mas = blocks(rng, h - street, w, tpm, row_h, col_w, 0.012, palette, spread, joint_colour,
                 bond=brick)  # fmt: skip
    mas *= 1.0 + fbm(rng, h - street, w, tpm, PLASTER_OCTAVES[:5])[..., None]
    img[street:] = mas
    u8 = to_u8(img)
    speckles(rng, u8, tpm, 60.0, (0.01, 0.05), 0.35)
    speckles(rng, u8, tpm, 4.0, (0.06, 0.35), 0.25)
    strokes(rng, u8, tpm, 0.4, (0.2, 1.0), (0.003, 0.008), dark=True)  # cracks
    texts(rng, u8, tpm, 0.12, (0.1, 0.4), rows=(0, street))  # signs, upper floors
    posters(rng, u8, tpm, 0.05, (0.3, 1.0), rows=(0, street))
    low = (street, h)
    posters(rng, u8, tpm, 0.25, (0.25, 1.0), rows=low)
    texts(rng, u8, tpm, 1.0, (0.05, 0.5), rows=low)
    strokes(rng, u8, tpm, 1.0, (0.1, 0.6), (0.01, 0.04), rows=low)
    return u8


def _tex_ground(rng: np.random.Generator, ch: Chart, tpm: float) -> Image:
    """Paving slabs along the facades, asphalt with markings, stains and cracks beyond."""
    h, w = ch.th, ch.tw
    x = (np.arange(w) + 0.5) / tpm
    y = ch.height_m - (np.arange(h) + 0.5) / tpm
    dist = np.minimum(x[None, :], y[:, None])
    walk = 3.5
    asphalt = shade_base(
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
    paving *= 1.0 + fbm(rng, h, w, tpm, PLASTER_OCTAVES[:5])[..., None]
    jt = 0.012
    joint = ((x % slab) < jt)[None, :] | ((y % slab) < jt)[:, None]
    paving[joint] = (0.35, 0.34, 0.33)
    img = np.where((dist < walk)[..., None], paving, asphalt)
    kerb = (dist >= walk) & (dist < walk + 0.15)
    img[kerb] = np.array([0.75, 0.74, 0.72], np.float32) * (
        1.0 + noise(rng, h, w, 0.03 * tpm)[kerb, None] * 0.08
    )
    u8 = to_u8(img)
    speckles(rng, u8, tpm, 120.0, (0.005, 0.03), 0.5)  # gravel, pits
    speckles(rng, u8, tpm, 2.0, (0.1, 0.8), 0.35)  # stains, oil
    strokes(rng, u8, tpm, 0.3, (0.3, 1.5), (0.004, 0.01), dark=True)  # cracks
    # painted markings on the asphalt: lines, arrows, letters, manholes
    for _ in range(poisson_count(rng, w * h / tpm**2, 0.02)):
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
            text(rng, u8, cx, cy, rng.uniform(0.3, 0.9) * tpm, paint, n=int(rng.integers(2, 5)))
        else:
            rad = int(0.3 * tpm)
            cv2.circle(u8, (cx, cy), rad, (60, 60, 62), -1, cv2.LINE_AA)
            for k in range(-rad, rad, max(2, int(0.05 * tpm))):
                cv2.line(u8, (cx - rad, cy + k), (cx + rad, cy + k), (95, 95, 98), 1)
            cv2.circle(u8, (cx, cy), rad, (40, 40, 40), max(1, int(0.03 * tpm)), cv2.LINE_AA)
    texts(rng, u8, tpm, 0.05, (0.05, 0.2))  # chalk, stencils
    return u8


def _tex_glass(rng: np.random.Generator, ch: Chart, tpm: float, shop: bool) -> Image:
    """A window: dark glass with sky reflections, a frame and mullions (shops: displays)."""
    h, w = ch.th, ch.tw
    yy = np.linspace(0, 1, h, dtype=np.float32)[:, None, None]
    base = np.array([0.16, 0.22, 0.30], np.float32) + yy * np.array([0.08, 0.08, 0.06], np.float32)
    img = base * (1.0 + fbm(rng, h, w, tpm, ((0.05, 0.1), (0.3, 0.25), (1.0, 0.3)))[..., None])
    img = np.broadcast_to(img, (h, w, 3)).copy()
    u8 = to_u8(img)
    if shop:
        posters(rng, u8, tpm, 3.0, (0.15, 0.6))
        texts(rng, u8, tpm, 3.0, (0.05, 0.3))
    elif rng.random() < 0.5:  # curtains
        cv2.rectangle(u8, (0, 0), (int(w * rng.uniform(0.2, 0.5)), h), rand_colour(rng, 0.4), -1)
        speckles(rng, u8, tpm, 80.0, (0.02, 0.08), 0.3)
    strokes(rng, u8, tpm, 2.0, (0.1, 0.4), (0.004, 0.01))  # reflections, dirt
    frame = rand_colour(rng, 0.3)
    t = max(1, int(0.05 * tpm))
    cv2.rectangle(u8, (0, 0), (w - 1, h - 1), frame, 2 * t)
    cv2.line(u8, (w // 2, 0), (w // 2, h), frame, t)
    cv2.line(u8, (0, int(h * rng.uniform(0.25, 0.45))), (w, int(h * 0.35)), frame, t)
    return u8


def _tex_door(rng: np.random.Generator, ch: Chart, tpm: float, shutter: bool) -> Image:
    """A panelled door or a roller shutter with graffiti."""
    h, w = ch.th, ch.tw
    img = shade_base(rng, h, w, tpm, np.array(rand_colour(rng, 0.6)) / 255 * 0.8 + 0.1)
    u8 = to_u8(img)
    if shutter:
        step = max(2, int(0.08 * tpm))
        for y in range(0, h, step):
            cv2.line(u8, (0, y), (w, y), scaled(u8, w // 2, y, 0.6), max(1, step // 5))
        texts(rng, u8, tpm, 4.0, (0.15, 0.8))
        strokes(rng, u8, tpm, 4.0, (0.2, 0.8), (0.02, 0.05))
    else:
        m = max(2, int(0.12 * tpm))
        for y0, y1 in ((m, h // 2 - m // 2), (h // 2 + m // 2, h - m)):
            cv2.rectangle(
                u8, (m, y0), (w - m, y1), scaled(u8, w // 2, y0, 0.7), max(1, int(0.02 * tpm))
            )
        cv2.circle(u8, (int(w * 0.85), h // 2), max(1, int(0.04 * tpm)), (200, 190, 120), -1)
        text(rng, u8, int(w * 0.3), int(h * 0.2), 0.15 * tpm, (230, 230, 230), n=2)
        speckles(rng, u8, tpm, 30.0, (0.01, 0.06), 0.3)
        texts(rng, u8, tpm, 3.0, (0.04, 0.15))
    return u8


def _tex_object(rng: np.random.Generator, ch: Chart, tpm: float) -> Image:
    """Concrete, painted metal, wood or window reveals, with stains, stickers and tags."""
    h, w = ch.th, ch.tw
    if ch.kind == "concrete":
        img = shade_base(rng, h, w, tpm, np.array([0.66, 0.65, 0.62]) * rng.uniform(0.85, 1.1))
    elif ch.kind == "metal":
        img = shade_base(
            rng, h, w, tpm, np.array(rand_colour(rng, 0.7)) / 255 * 0.7 + 0.15, PLASTER_OCTAVES[:5]
        )
    elif ch.kind == "wood":
        img = blocks(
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
        img *= 1.0 + fbm(rng, h, w, tpm, ((0.01, 0.08), (0.05, 0.06)))[..., None]
    else:  # reveal: plaster of the opening
        img = shade_base(rng, h, w, tpm, np.array([0.74, 0.70, 0.62]) * rng.uniform(0.85, 1.1))
    u8 = to_u8(img)
    speckles(rng, u8, tpm, 60.0, (0.01, 0.05), 0.35)
    speckles(rng, u8, tpm, 5.0, (0.05, 0.25), 0.3)
    if ch.kind != "reveal":
        posters(rng, u8, tpm, 0.6, (0.08, 0.4))
        texts(rng, u8, tpm, 2.0, (0.04, 0.3))
        strokes(rng, u8, tpm, 1.5, (0.1, 0.5), (0.01, 0.03))
    return u8


def texture(rng: np.random.Generator, ch: Chart, tpm: float) -> Image:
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
