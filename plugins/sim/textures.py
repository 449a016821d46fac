"""Procedural textures (seeded numpy noise, stripes, rust, labels, concrete). No image files.

Every function returns a BGR ``uint8`` image of the requested size ``(width, height)`` in
texels and is a pure function of its arguments (same seed ⇒ same texture).
"""

from __future__ import annotations

import cv2
import numpy as np


def smooth_noise(rng: np.random.Generator, width: int, height: int, cell_px: float) -> np.ndarray:
    """Value noise in [-1, 1]: a coarse random grid (one value per ``cell_px`` texels)
    enlarged with bicubic interpolation. float32, height × width."""
    gw = max(2, int(np.ceil(width / cell_px)) + 1)
    gh = max(2, int(np.ceil(height / cell_px)) + 1)
    grid = rng.uniform(-1.0, 1.0, size=(gh, gw)).astype(np.float32)
    return np.clip(cv2.resize(grid, (width, height), interpolation=cv2.INTER_CUBIC), -1.0, 1.0)


def fractal_noise(
    rng: np.random.Generator, width: int, height: int, cell_px: float, octaves: int = 4
) -> np.ndarray:
    """Sum of ``octaves`` value-noise layers, each half the cell size and half the amplitude;
    roughly in [-1, 1]. float32."""
    out = np.zeros((height, width), np.float32)
    amp, total = 1.0, 0.0
    for _ in range(octaves):
        out += amp * smooth_noise(rng, width, height, max(1.0, cell_px))
        total += amp
        amp *= 0.5
        cell_px /= 2.0
    return out / total


def _tint(colour_bgr: tuple[int, int, int], luminance: np.ndarray) -> np.ndarray:
    """Colour × per-texel luminance factor (float32 H×W) → float32 H×W×3."""
    return luminance[..., None] * np.asarray(colour_bgr, np.float32)[None, None, :]


def _to_u8(img: np.ndarray) -> np.ndarray:
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def paint(
    rng: np.random.Generator,
    size: tuple[int, int],
    colour_bgr: tuple[int, int, int],
    *,
    variation: float = 0.04,
) -> np.ndarray:
    """A large painted area: nearly uniform colour, faint low-frequency mottling, a few
    scratches."""
    w, h = size
    lum = 1.0 + variation * fractal_noise(rng, w, h, max(w, h) / 3.0, 3)
    img = _tint(colour_bgr, lum)
    for _ in range(int(rng.integers(1, 4))):
        p0 = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        p1 = (
            p0[0] + int(rng.integers(-w // 4, w // 4 + 1)),
            p0[1] + int(rng.integers(-h // 8, h // 8 + 1)),
        )
        shade = float(rng.uniform(0.75, 1.2))
        cv2.line(img, p0, p1, tuple(float(c) * shade for c in colour_bgr), 1, cv2.LINE_AA)
    return _to_u8(img)


def rust(
    rng: np.random.Generator, size: tuple[int, int], colour_bgr: tuple[int, int, int]
) -> np.ndarray:
    """Paint with rust blotches (thresholded fractal noise mixed towards brown) and speckle."""
    w, h = size
    base = paint(rng, size, colour_bgr).astype(np.float32)
    n = fractal_noise(rng, w, h, max(8.0, min(w, h) / 4.0), 5)
    alpha = np.clip((n - 0.15) * 4.0, 0.0, 1.0)[..., None]
    rust_col = np.array([30, 60, 120], np.float32)  # BGR brown
    grain = (1.0 + 0.2 * rng.standard_normal((h, w, 1))).astype(np.float32)
    img = base * (1 - alpha) + rust_col * grain * alpha
    return _to_u8(img)


def stripes(
    rng: np.random.Generator,
    size: tuple[int, int],
    colour_bgr: tuple[int, int, int],
    *,
    band_frac: float = 0.22,
) -> np.ndarray:
    """Paint with a yellow/black diagonal hazard band across the bottom."""
    w, h = size
    img = paint(rng, size, colour_bgr).astype(np.float32)
    band = max(2, int(h * band_frac))
    yy, xx = np.mgrid[0:band, 0:w]
    period = max(8, band)
    on = ((xx + yy) // (period // 2)) % 2 == 0
    yellow = np.array([20, 200, 235], np.float32)
    black = np.array([25, 25, 25], np.float32)
    img[h - band :] = np.where(on[..., None], yellow, black)
    return _to_u8(img)


def label(
    rng: np.random.Generator, size: tuple[int, int], colour_bgr: tuple[int, int, int], text: str
) -> np.ndarray:
    """Paint with a white name plate: ``text`` in black, a bar code and a warning triangle."""
    w, h = size
    img = paint(rng, size, colour_bgr)
    pw, ph = int(w * 0.5), int(h * 0.28)
    x0, y0 = int(w * 0.25), int(h * 0.18)
    cv2.rectangle(img, (x0, y0), (x0 + pw, y0 + ph), (235, 238, 240), -1)
    cv2.rectangle(img, (x0, y0), (x0 + pw, y0 + ph), (40, 40, 40), max(1, ph // 40))
    scale = ph / 70.0
    cv2.putText(
        img,
        text or "UNIT",
        (x0 + pw // 12, y0 + int(ph * 0.55)),
        cv2.FONT_HERSHEY_DUPLEX,
        scale,
        (20, 20, 20),
        max(1, int(scale * 2)),
        cv2.LINE_AA,
    )
    bx = x0 + pw // 12
    for _ in range(30):
        bw = int(rng.integers(1, max(2, pw // 60)))
        if bx + bw > x0 + pw - pw // 12:
            break
        cv2.rectangle(
            img, (bx, y0 + int(ph * 0.68)), (bx + bw, y0 + int(ph * 0.9)), (15, 15, 15), -1
        )
        bx += bw + int(rng.integers(1, max(2, pw // 50)))
    tri = np.array([[w * 0.8, h * 0.62], [w * 0.9, h * 0.62], [w * 0.85, h * 0.53]], np.int32)
    cv2.fillConvexPoly(img, tri, (20, 200, 235), cv2.LINE_AA)
    cv2.polylines(img, [tri], True, (20, 20, 20), max(1, w // 300), cv2.LINE_AA)
    return img


def metal(
    rng: np.random.Generator, size: tuple[int, int], colour_bgr: tuple[int, int, int]
) -> np.ndarray:
    """Brushed metal: noise stretched along the texture's x axis."""
    w, h = size
    n: np.ndarray = rng.standard_normal((h, w)).astype(np.float32)
    n = cv2.blur(n, (max(3, w // 8), 1))
    n = n / max(1e-6, float(n.std()))
    lum = 1.0 + 0.06 * n + 0.05 * fractal_noise(rng, w, h, max(w, h) / 2.0, 2)
    return _to_u8(_tint(colour_bgr, lum))


def concrete(
    rng: np.random.Generator, size: tuple[int, int], colour_bgr: tuple[int, int, int]
) -> np.ndarray:
    """Concrete floor tile: multi-scale grey noise, stains, fine grain, expansion joints at
    the tile's edges (the tile repeats)."""
    w, h = size
    lum = 1.0 + 0.10 * fractal_noise(rng, w, h, w / 4.0, 5)
    lum += 0.05 * rng.standard_normal((h, w)).astype(np.float32)
    stains = fractal_noise(rng, w, h, w / 3.0, 3)
    lum -= 0.18 * np.clip(stains - 0.35, 0, 1)
    img = _tint(colour_bgr, lum)
    joint = max(1, w // 256)
    img[:joint] *= 0.55
    img[:, :joint] *= 0.55
    for _ in range(3):  # cracks
        pts = [(int(rng.integers(0, w)), int(rng.integers(0, h)))]
        for _ in range(8):
            x, y = pts[-1]
            pts.append(
                (
                    x + int(rng.integers(-w // 20, w // 20 + 1)),
                    y + int(rng.integers(-h // 20, h // 20 + 1)),
                )
            )
        cv2.polylines(
            img,
            [np.array(pts, np.int32)],
            False,
            tuple(0.6 * c for c in colour_bgr),
            1,
            cv2.LINE_AA,
        )
    return _to_u8(img)


def wall(
    rng: np.random.Generator,
    size: tuple[int, int],
    colour_bgr: tuple[int, int, int],
    height_m: float,
) -> np.ndarray:
    """Painted block wall: a darker dado band up to 1.1 m, block joints every 0.2 m, grime
    near the floor. ``size`` covers the wall's full height ``height_m``."""
    w, h = size
    img = paint(rng, size, colour_bgr, variation=0.05).astype(np.float32)
    px_per_m = h / height_m
    dado = int(h - 1.1 * px_per_m)
    img[max(0, dado) :] *= np.array([0.62, 0.7, 0.72], np.float32)
    step = max(2, int(0.2 * px_per_m))
    for y in range(h - 1, 0, -step):
        img[y : y + 1] *= 0.8
    for i, y in enumerate(range(h - 1, 0, -step)):
        off = 0 if i % 2 == 0 else step
        for x in range(off, w, 2 * step):
            img[max(0, y - step) : y, x : x + 1] *= 0.85
    grime = np.clip(fractal_noise(rng, w, h, w / 6.0, 4), 0, 1)
    ramp = np.linspace(0.0, 1.0, h, dtype=np.float32)[:, None] ** 4
    img *= (1.0 - 0.35 * grime * ramp)[..., None]
    return _to_u8(img)


def mat(
    rng: np.random.Generator, size: tuple[int, int], colour_bgr: tuple[int, int, int]
) -> np.ndarray:
    """The homogeneous sheet a marker is printed on: uniform colour, very faint grain."""
    w, h = size
    lum = 1.0 + 0.01 * smooth_noise(rng, w, h, max(w, h) / 2.0)
    return _to_u8(_tint(colour_bgr, lum))
