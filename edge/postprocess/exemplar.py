"""Exemplar-based inpainting (Criminisi, Pérez and Toyama, 2004), vectorised with OpenCV.

The hole is filled patch by patch from its border inwards. Each step takes the border
patch with the highest priority — confidence (how much of it is known, and how reliably)
times the data term (how strongly an isophote, an edge of the known image, runs into the
hole) — finds the fully known patch of the surroundings that matches its known pixels
best (sum of squared differences over the known pixels, for every candidate at once as
one matrix product) and copies that patch's pixels into the unknown ones. Structure (edges, the
boundary of a mat) is therefore continued first and texture is copied, not blurred:
the behaviour of the exemplar methods the paper used (its Coherency Sensitive Hashing
is a faster way to find the same kind of matches).

Two bounds keep it at a fraction of a second per marker: the work happens in a window
around the hole (``search`` times the hole's size on each side), at a scale that makes
the hole ``max_hole_px`` across (the fill is resampled back and only the hole's pixels
are replaced). :func:`inpaint_exemplar_plane` works in the marker's plane seen face-on
(:mod:`edge.postprocess.rectify`), :func:`inpaint_exemplar` in the image. Deterministic: the same input gives the same bytes (no random
search), which keeps batch results identical across engines.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from edge.postprocess.rectify import plane_rect
from edge.types import Intrinsics


@dataclass(frozen=True)
class ExemplarSettings:
    """``patch`` side of the square patches at the work scale (odd, px); ``max_hole_px``
    the hole's extent at the work scale (in the image: larger holes are filled at a
    scale that brings them to this size; in the plane: always this many texels);
    ``search`` the margin of the search window around the hole in units of the hole's
    extent; ``batch`` border patches filled per step; ``texture_sigma`` (texels) the
    Gaussian that splits the plane's texture from its shading (the plane fill copies
    the texture, Telea supplies the shading)."""

    patch: int = 5
    max_hole_px: int = 48
    search: float = 0.5
    batch: int = 4
    texture_sigma: float = 2.0

    def __post_init__(self) -> None:
        if self.patch < 3 or self.patch % 2 == 0:
            raise ValueError(f"exemplar patch must be an odd size >= 3, got {self.patch}")
        if self.max_hole_px < 8:
            raise ValueError(f"exemplar max_hole_px must be >= 8, got {self.max_hole_px}")
        if self.search <= 0:
            raise ValueError(f"exemplar search must be > 0, got {self.search}")


def inpaint_exemplar(
    image: np.ndarray, mask: np.ndarray, settings: ExemplarSettings = ExemplarSettings()
) -> np.ndarray:
    """``image`` (uint8 H×W×3 or H×W) with the pixels where ``mask`` is non-zero filled
    from the surroundings; every other pixel is returned unchanged."""
    hole = np.asarray(mask) > 0
    if not hole.any():
        return image.copy()
    out = image.copy()
    h, w = hole.shape
    ys, xs = np.nonzero(hole)
    y0, y1, x0, x1 = int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1
    extent = max(y1 - y0, x1 - x0)
    margin = int(np.ceil(settings.search * extent)) + settings.patch
    wy0, wy1 = max(0, y0 - margin), min(h, y1 + margin)
    wx0, wx1 = max(0, x0 - margin), min(w, x1 + margin)
    win = image[wy0:wy1, wx0:wx1]
    win_hole = hole[wy0:wy1, wx0:wx1]
    scale = min(1.0, settings.max_hole_px / extent)
    if scale < 1.0:
        size = (max(1, round(win.shape[1] * scale)), max(1, round(win.shape[0] * scale)))
        small = cv2.resize(win, size, interpolation=cv2.INTER_AREA)
        small_hole = cv2.resize(win_hole.astype(np.uint8), size, interpolation=cv2.INTER_AREA) > 0
        filled = _fill(small, small_hole, settings.patch, settings.batch)
        up = cv2.resize(filled, (win.shape[1], win.shape[0]), interpolation=cv2.INTER_CUBIC)
    else:
        up = _fill(win, win_hole, settings.patch, settings.batch)
    region = out[wy0:wy1, wx0:wx1]
    region[win_hole] = up[win_hole]
    return out


def inpaint_exemplar_plane(
    image: np.ndarray,
    mask: np.ndarray,
    intrinsics: Intrinsics,
    R_cm: np.ndarray,
    t_cm: np.ndarray,
    settings: ExemplarSettings = ExemplarSettings(),
) -> np.ndarray:
    """Structure + texture fill in the marker's plane seen face-on
    (:mod:`edge.postprocess.rectify`), after Bertalmio et al. (2003): the image around
    the hole is resampled onto the MCS plane at a scale that makes the hole
    ``max_hole_px`` texels across; its texture (the image minus its local mean) is
    filled there patch by patch and read back through the same geometry, and added to
    the shading that Telea's diffusion gives the hole. Patches are metric (a 5-texel
    patch is the same piece of sheet at 0.5 m and at 2 m), and a sheet border too thin to
    hold a patch still gives its colour (a pure exemplar fill copies the floor into it).
    Falls back to :func:`inpaint_exemplar` when the hole is not on the plane."""
    hole = np.asarray(mask) > 0
    if not hole.any():
        return image.copy()
    got = plane_rect(hole, intrinsics, R_cm, t_cm, settings.max_hole_px, settings.search)
    if got is None:
        return inpaint_exemplar(image, mask, settings)
    rect, xy, pix = got
    h, w = hole.shape
    tex = cv2.remap(
        image, rect.map_x, rect.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    ix = np.clip(np.round(rect.map_x).astype(np.int64), 0, w - 1)
    iy = np.clip(np.round(rect.map_y).astype(np.int64), 0, h - 1)
    # texels that sample the hole, one texel wider (bilinear sampling mixes its border in)
    tex_hole = (
        cv2.dilate((hole[iy, ix] & rect.valid).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    )
    residual = _residual(tex, tex_hole | ~rect.valid, settings.texture_sigma)
    filled = _fill(residual, tex_hole, settings.patch, settings.batch, rect.valid, as_float=True)
    tc = rect.texel_of(xy).astype(np.float32)
    # cv2.remap takes maps of < 32767 columns: read the hole back in rows of 4096
    cols = 4096
    n = len(tc)
    padded = np.zeros(((n + cols - 1) // cols * cols, 2), np.float32)
    padded[:n] = tc
    texture = cv2.remap(
        filled,
        padded[:, 0].reshape(-1, cols),
        padded[:, 1].reshape(-1, cols),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    texture = texture.reshape((-1, *image.shape[2:]))[:n]
    structure = cv2.inpaint(image, hole.astype(np.uint8) * 255, 5, cv2.INPAINT_TELEA)
    out = image.copy()
    xs, ys = pix[:, 0].astype(np.int64), pix[:, 1].astype(np.int64)
    out[ys, xs] = np.clip(structure[ys, xs].astype(np.float32) + texture + 0.5, 0, 255).astype(
        np.uint8
    )
    return out


def _residual(image: np.ndarray, unknown: np.ndarray, sigma: float) -> np.ndarray:
    """``image`` minus its local mean over the known pixels (normalised Gaussian blur):
    the texture, zero-mean, without the shading and colour the structure fill supplies."""
    img = image.astype(np.float32)
    if img.ndim == 2:
        img = img[..., None]
    known = (~unknown).astype(np.float32)
    num = cv2.GaussianBlur(img * known[..., None], (0, 0), sigma)
    if num.ndim == 2:
        num = num[..., None]
    den = cv2.GaussianBlur(known, (0, 0), sigma)[..., None]
    res = (img - num / np.maximum(den, 1e-6)) * known[..., None]
    return res[..., 0] if image.ndim == 2 else res


def _fill(
    image: np.ndarray,
    hole: np.ndarray,
    patch: int,
    batch: int,
    valid: np.ndarray | None = None,
    as_float: bool = False,
) -> np.ndarray:
    """Criminisi fill of ``hole`` in ``image`` (the whole array is the search window;
    pixels outside ``valid`` are neither filled nor copied from).

    Up to ``batch`` border patches that do not overlap are filled per step, highest
    priority first; their best source patches are found together with one matrix
    product (masked SSD = Σm·s² − 2·Σm·t·s + Σm·t² over every source patch ``s``)."""
    r = patch // 2
    img = image.astype(np.float32)
    if img.ndim == 2:
        img = img[..., None]
    h, w, ch = img.shape
    # Pad by r so every patch centred in the window is inside the array; the padding is
    # neither hole nor source.
    img = np.pad(img, ((r, r), (r, r), (0, 0)), mode="edge")
    unknown = np.pad(hole, r, mode="constant", constant_values=False)
    inside = np.ones((h, w), bool) if valid is None else np.asarray(valid, bool) | hole
    inside = np.pad(inside, r, mode="constant", constant_values=False)
    confidence = (~unknown & inside).astype(np.float32)
    kernel = np.ones((patch, patch), np.uint8)
    # Source patches: centres whose whole patch is known and inside the window.
    source_ok = cv2.erode((~unknown & inside).astype(np.uint8), kernel, borderValue=0) > 0
    sy, sx = np.nonzero(source_ok)
    if len(sy) == 0:
        return image.astype(np.float32) if as_float else image.copy()
    offs = np.arange(-r, r + 1)
    dy, dx = np.meshgrid(offs, offs, indexing="ij")
    # S: one row per source patch, patch pixels × channels (float32)
    S = img[sy[:, None] + dy.ravel(), sx[:, None] + dx.ravel()].reshape(len(sy), -1)
    S2 = S * S
    grey = img.mean(axis=2)
    ones3 = np.ones((3, 3), np.uint8)
    while True:
        known = ~unknown
        front = unknown & inside & (cv2.dilate(known.astype(np.uint8), ones3) > 0)
        if not front.any():
            break
        conf = cv2.boxFilter(confidence, -1, (patch, patch), normalize=True)
        m = unknown.astype(np.float32)
        nx = cv2.Sobel(m, cv2.CV_32F, 1, 0, ksize=3)
        ny = cv2.Sobel(m, cv2.CV_32F, 0, 1, ksize=3)
        g = np.where(known, grey, 0.0).astype(np.float32)
        gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3)
        fy, fx = np.nonzero(front)
        # data term: |isophote · normal| (isophote = gradient turned by 90°)
        dot = np.abs(-gy[fy, fx] * nx[fy, fx] + gx[fy, fx] * ny[fy, fx])
        norm = np.hypot(nx[fy, fx], ny[fy, fx]) + 1e-6
        prio = conf[fy, fx] * (dot / norm / 255.0 + 1e-3)
        order = np.argsort(-prio, kind="stable")
        chosen: list[int] = []
        for k in order:
            if len(chosen) == batch:
                break
            if all(abs(fy[k] - fy[c]) > 2 * r or abs(fx[k] - fx[c]) > 2 * r for c in chosen):
                chosen.append(int(k))
        cy, cx = fy[chosen], fx[chosen]
        T = img[cy[:, None] + dy.ravel(), cx[:, None] + dx.ravel()].reshape(len(chosen), -1)
        usable = known & inside
        M = np.repeat(usable[cy[:, None] + dy.ravel(), cx[:, None] + dx.ravel()], ch, axis=1)
        M = M.reshape(len(chosen), -1).astype(np.float32)
        # + Σm·t², constant per target. cv2.gemm, not numpy's BLAS: these products are
        # small, and a multi-threaded BLAS on a busy machine made them 5x slower here.
        none: Any = None  # OpenCV's stubs want an array for the unused src3
        ssd = np.asarray(cv2.gemm(S2, M, 1.0, none, 0.0, flags=cv2.GEMM_2_T)) - 2.0 * np.asarray(
            cv2.gemm(S, M * T, 1.0, none, 0.0, flags=cv2.GEMM_2_T)
        )
        best = np.argmin(ssd, axis=0)
        for j, (py, px) in enumerate(zip(cy.tolist(), cx.tolist())):
            sl = (slice(py - r, py + r + 1), slice(px - r, px + r + 1))
            fill = unknown[sl].copy()
            src = S[best[j]].reshape(patch, patch, ch)
            img[sl][fill] = src[fill]
            grey[sl][fill] = src[fill].mean(axis=1)
            confidence[sl][fill] = conf[py, px]
            unknown[sl][fill] = False
    out = img[r:-r, r:-r]
    if not as_float:
        out = np.clip(out + 0.5, 0, 255).astype(np.uint8)
    return out[..., 0] if image.ndim == 2 else out
