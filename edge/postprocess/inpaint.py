"""Marker inpainting: fill a sample's marker mask (:mod:`edge.postprocess.mask`) from its
surroundings, by one of :data:`METHODS` (chosen by config, ``postprocess.inpaint``):

* ``ns`` (default) — ``cv2.inpaint`` with the Navier–Stokes method (isophotes continued
  into the hole); the best measured and one of the fast ones;
* ``telea`` — ``cv2.inpaint`` with Telea's fast marching method (diffusion of the
  border inwards, weighted along isophotes);
* ``exemplar`` — this project's exemplar (patch-copying, Criminisi-style) fill in the
  marker's plane seen face-on (:mod:`edge.postprocess.exemplar`); in the image when the
  rig's elements do not share the MCS plane;
* ``patchmatch`` — PyPatchMatch (the ``patchmatch`` extra), PatchMatch-based
  multi-scale completion in the image, with a fixed seed.

Quality and time of each are measured against the simulator's marker-free render
(``bench/bench_postprocess.py --only inpaint``, ``docs/postprocess.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from edge.errors import ConfigError
from edge.postprocess.exemplar import ExemplarSettings, inpaint_exemplar, inpaint_exemplar_plane
from edge.types import Intrinsics

METHODS = ("telea", "ns", "exemplar", "patchmatch")
PATCHMATCH_SEED = 20240601


@dataclass(frozen=True)
class InpaintSettings:
    """``method`` (one of :data:`METHODS`); ``radius_px`` the neighbourhood of the
    ``cv2.inpaint`` methods; ``exemplar`` the exemplar fill's settings;
    ``patchmatch_patch`` PyPatchMatch's patch radius."""

    method: str = "ns"  # the best PSNR/SSIM at 0.5, 1 and 2 m (docs/postprocess.md)
    radius_px: int = 5
    exemplar: ExemplarSettings = field(default_factory=ExemplarSettings)
    patchmatch_patch: int = 3

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(
                f"postprocess.inpaint must be one of {', '.join(METHODS)}, got {self.method!r}"
            )
        if self.radius_px < 1:
            raise ConfigError(f"postprocess.inpaint_radius_px must be >= 1, got {self.radius_px}")


def inpaint(
    image: np.ndarray,
    mask: np.ndarray,
    settings: InpaintSettings,
    intrinsics: Intrinsics | None = None,
    cam_from_mcs: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """``image`` with the non-zero pixels of ``mask`` filled; the others unchanged.

    ``intrinsics`` and ``cam_from_mcs`` (``T_cam←MCS``) let the exemplar method work in
    the marker's plane; without them it works in the image."""
    m = (np.asarray(mask) > 0).astype(np.uint8) * 255
    if not m.any():
        return image.copy()
    if settings.method in ("telea", "ns"):
        flag = cv2.INPAINT_TELEA if settings.method == "telea" else cv2.INPAINT_NS
        return cv2.inpaint(image, m, settings.radius_px, flag)
    if settings.method == "exemplar":
        if intrinsics is not None and cam_from_mcs is not None:
            R, t = cam_from_mcs
            return inpaint_exemplar_plane(image, m, intrinsics, R, t, settings.exemplar)
        return inpaint_exemplar(image, m, settings.exemplar)
    return _patchmatch(image, m, settings.patchmatch_patch)


def _patchmatch(image: np.ndarray, mask: np.ndarray, patch: int) -> np.ndarray:
    try:
        import patchmatch
    except ImportError as exc:
        raise ConfigError(
            "postprocess.inpaint = 'patchmatch' needs PyPatchMatch: pip install -e '.[patchmatch]'"
        ) from exc
    grey = image.ndim == 2
    rgb = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if grey else image
    patchmatch.set_random_seed(PATCHMATCH_SEED)
    out = patchmatch.inpaint(np.ascontiguousarray(rgb), mask, patch_size=patch)
    return cv2.cvtColor(out, cv2.COLOR_BGR2GRAY) if grey else out
