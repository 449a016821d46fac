"""Inpainting quality inside the filled region, against a marker-free reference.

PSNR over the masked pixels (all channels), and SSIM averaged over the masked pixels of
``skimage.metrics.structural_similarity``'s full map (grey, 7×7 Gaussian-free window as
skimage's default; the map is computed on the mask's bounding box grown by 8 px so the
window sees the surroundings). scikit-image is in the ``test`` extra.
"""

from __future__ import annotations

import math

import cv2
import numpy as np


def psnr_in(mask: np.ndarray, image: np.ndarray, reference: np.ndarray) -> float:
    """Peak signal-to-noise ratio (dB, peak 255) over the pixels where ``mask`` > 0."""
    sel = np.asarray(mask) > 0
    err = image[sel].astype(np.float64) - reference[sel].astype(np.float64)
    mse = float(np.mean(err * err))
    return math.inf if mse == 0 else 10.0 * math.log10(255.0**2 / mse)


def ssim_in(mask: np.ndarray, image: np.ndarray, reference: np.ndarray) -> float:
    """Mean SSIM (grey) over the pixels where ``mask`` > 0."""
    from skimage.metrics import structural_similarity

    sel = np.asarray(mask) > 0
    ys, xs = np.nonzero(sel)
    h, w = sel.shape
    y0, y1 = max(0, ys.min() - 8), min(h, ys.max() + 9)
    x0, x1 = max(0, xs.min() - 8), min(w, xs.max() + 9)

    def grey(a: np.ndarray) -> np.ndarray:
        a = a[y0:y1, x0:x1]
        return a if a.ndim == 2 else cv2.cvtColor(a, cv2.COLOR_BGR2GRAY)

    _, full = structural_similarity(grey(image), grey(reference), data_range=255, full=True)
    return float(full[sel[y0:y1, x0:x1]].mean())
