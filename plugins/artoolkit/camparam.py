"""Read ARToolKit camera parameter files (``camera_para.dat``, ``ARParam``).

Binary, big-endian: ``xsize``, ``ysize`` (int32), ``mat`` (3×4 doubles, the ideal pinhole
projection in pixels), then ``dist_factor`` doubles whose count gives the distortion
function version (artoolkitX ``paramFile.c``): 4 → version 1, 5 → 2, 6 → 3, 9 → 4,
17 → 5. Version 4 (what ``camera_para4.dat`` holds) is OpenCV's model with a scale:
``dist_factor = (k1, k2, p1, p2, fx, fy, cx, cy, s)``; the observed pixel of an ideal pixel
``(ix, iy)`` is ``distort((ix − cx)·s/fx, (iy − cy)·s/fy)·(fx, fy) + (cx, cy)``
(``arParamIdeal2Observ``). In OpenCV terms the observed image has the camera matrix
``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` and distortion ``(k1, k2, p1, p2, 0)``: that is
what :func:`load_camera_param` returns. Version 1 (``(x0, y0, f, p)``, radial
``1 − p·10⁻⁸·d²`` in pixels scaled by ``f``) is converted to the equivalent OpenCV ``k1``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge import ConfigError, Intrinsics

_DIST_COUNT_TO_VERSION = {4: 1, 5: 2, 6: 3, 9: 4, 17: 5}


@dataclass(frozen=True)
class ARParam:
    """The raw content of an ARToolKit camera parameter file (pixels)."""

    xsize: int
    ysize: int
    mat: np.ndarray  # 3×4
    dist_factor: np.ndarray
    dist_function_version: int

    def change_size(self, xsize: int, ysize: int) -> ARParam:
        """Same camera at another resolution, as ``arParamChangeSize`` does it (plain scale of
        the pixel quantities, no half-pixel shift)."""
        s = xsize / self.xsize
        mat = self.mat.copy()
        mat[0:2, :] *= s
        df = self.dist_factor.copy()
        if self.dist_function_version == 4:
            df[4:8] *= s
        elif self.dist_function_version == 1:
            df[0:2] *= s
            df[3] /= s * s
        else:
            raise ConfigError(
                f"ARToolKit distortion version {self.dist_function_version} is not supported "
                "(versions 1 and 4 are)"
            )
        return ARParam(xsize, ysize, mat, df, self.dist_function_version)

    def to_intrinsics(self) -> Intrinsics:
        """OpenCV pinhole + distortion of the *observed* image (see module docstring)."""
        df = self.dist_factor
        if self.dist_function_version == 4:
            k1, k2, p1, p2, fx, fy, cx, cy, _s = df
            K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
            dist = np.array([k1, k2, p1, p2, 0.0])
        elif self.dist_function_version == 1:
            x0, y0, f, p = df
            # ideal pixel offset u_i = fx·xn; observed offset u_o = f·u_i·(1 − p·1e-8·f²·r_i²)
            fx, fy = self.mat[0, 0] * f, self.mat[1, 1] * f
            k1 = -p * 1e-8 * (self.mat[0, 0] * f) ** 2
            K = np.array([[fx, 0.0, x0], [0.0, fy, y0], [0.0, 0.0, 1.0]])
            dist = np.array([k1, 0.0, 0.0, 0.0, 0.0])
        else:
            raise ConfigError(
                f"ARToolKit distortion version {self.dist_function_version} is not supported "
                "(versions 1 and 4 are)"
            )
        return Intrinsics(K=K, dist=dist, size=(self.xsize, self.ysize))


def read_arparam(path: str | Path) -> ARParam:
    """Parse an ARToolKit ``ARParam`` file. Raises :class:`ConfigError` naming the file."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"camera parameter file {path}: cannot read: {exc.strerror}") from exc
    n_dist, rem = divmod(len(data) - 8 - 96, 8)
    if rem or n_dist not in _DIST_COUNT_TO_VERSION:
        raise ConfigError(
            f"camera parameter file {path}: {len(data)} bytes is no ARParam size "
            "(136, 144, 152, 176 or 240 bytes for versions 1–5)"
        )
    xsize, ysize = (int(v) for v in np.frombuffer(data[:8], dtype=">i4"))
    doubles = np.frombuffer(data[8:], dtype=">f8").astype(np.float64)
    if xsize <= 0 or ysize <= 0 or not np.all(np.isfinite(doubles)):
        raise ConfigError(
            f"camera parameter file {path}: image size {xsize}×{ysize} or values are invalid "
            "(is it big-endian ARParam?)"
        )
    return ARParam(
        xsize=xsize,
        ysize=ysize,
        mat=doubles[:12].reshape(3, 4).copy(),
        dist_factor=doubles[12:].copy(),
        dist_function_version=_DIST_COUNT_TO_VERSION[n_dist],
    )


def load_camera_param(
    path: str | Path, size: tuple[int, int] | None = None, crop: tuple[int, int] | None = None
) -> Intrinsics:
    """Intrinsics (OpenCV convention) from an ARToolKit camera file, optionally rescaled to
    ``size = (width, height)`` pixels like ``arParamChangeSize`` (the frame is the whole
    calibrated view, downscaled), or for a centred ``crop = (width, height)`` of the
    calibrated frame (same focal length and distortion, principal point shifted: a camera
    that delivers a smaller window at full resolution)."""
    param = read_arparam(path)
    if size is not None and crop is not None:
        raise ConfigError("camera parameters: give a rescaled size or a crop, not both")
    if crop is not None:
        w, h = int(crop[0]), int(crop[1])
        if not (0 < w <= param.xsize and 0 < h <= param.ysize):
            raise ConfigError(
                f"camera parameter file {path}: crop {w}x{h} does not fit its "
                f"{param.xsize}x{param.ysize} frame"
            )
        intr = param.to_intrinsics()
        K = intr.K.copy()
        K[0, 2] -= (param.xsize - w) / 2.0
        K[1, 2] -= (param.ysize - h) / 2.0
        return Intrinsics(K=K, dist=intr.dist.copy(), size=(w, h))
    if size is not None and (int(size[0]), int(size[1])) != (param.xsize, param.ysize):
        param = param.change_size(int(size[0]), int(size[1]))
    return param.to_intrinsics()
