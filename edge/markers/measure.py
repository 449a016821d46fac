"""Measuring rig elements of unknown pose from frames where they are seen with known ones.

An element marked ``"pose": "unknown"`` in a rig file (for example an extra small marker
placed against occlusion) is tracked on its own like any other; in every frame where the
rig pose ``T_cam←MCS`` is solved from the *known* elements, the unknown element's
``T_cam←element`` gives one sample of ``T_MCS←element = (T_cam←MCS)⁻¹ · T_cam←element``.
:func:`average_poses` fuses the samples robustly on SE(3): rotations by the chordal L2 mean
(SVD projection of the weighted sum of rotation matrices), translations by the weighted
mean, after iteratively discarding samples whose geodesic rotation distance or translation
distance to the current estimate exceeds a MAD-scaled bound (flipped single-marker poses and
misdetections are such outliers). :func:`measure_rig` returns the completed rig, which
:meth:`edge.rig.Rig.save` writes.

Units: metres, degrees only in reported spreads; frames as in :mod:`edge.types`.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace
from typing import cast

import numpy as np

from edge import geometry
from edge.errors import InputError
from edge.rig import Rig
from edge.types import Tracking


@dataclass
class ElementEstimate:
    """Result for one measured element: ``R``, ``t`` = ``T_MCS←element`` (metres);
    ``frames`` samples seen, ``inliers`` kept; spreads of the inliers about the estimate
    (RMS rotation angle in degrees, RMS position distance in metres)."""

    name: str
    R: np.ndarray
    t: np.ndarray
    frames: int
    inliers: int
    rot_rms_deg: float
    pos_rms_m: float


def chordal_mean(Rs: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted chordal L2 mean of rotation matrices (N×3×3): the rotation nearest (in the
    Frobenius norm) to the weighted sum, by SVD with the determinant fixed to +1."""
    M = np.einsum("n,nij->ij", weights, Rs)
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return cast("np.ndarray", U @ D @ Vt)


def average_poses(
    Rs: np.ndarray,
    ts: np.ndarray,
    weights: np.ndarray | None = None,
    min_rot_deg: float = 1.0,
    min_pos_m: float = 0.002,
    k_mad: float = 3.0,
    iterations: int = 5,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robust SE(3) average of poses ``(Rs[i], ts[i])``; returns ``(R, t, inlier_mask)``.

    A sample is an outlier when its rotation is farther than ``max(min_rot_deg, k_mad ·
    1.4826 · MAD)`` degrees from the estimate, or its position farther than the same rule in
    metres (floor ``min_pos_m``). Starts from the medoid (the sample with the smallest summed
    rotation distance to the others) so that up to half the samples may be outliers.
    """
    Rs = np.asarray(Rs, dtype=np.float64).reshape(-1, 3, 3)
    ts = np.asarray(ts, dtype=np.float64).reshape(-1, 3)
    n = len(Rs)
    if n == 0:
        raise InputError("average_poses: no samples")
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64).reshape(n)
    # medoid start (O(n²) but n is a few hundred at most)
    sub = np.arange(n) if n <= 200 else np.linspace(0, n - 1, 200).astype(int)
    cost = [sum(geometry.rotation_error_deg_matrices(Rs[i], Rs[j]) for j in sub) for i in sub]
    i0 = int(sub[int(np.argmin(cost))])
    R, t = Rs[i0], np.median(ts, axis=0)
    mask = np.ones(n, dtype=bool)
    for _ in range(iterations):
        dr = np.array([geometry.rotation_error_deg_matrices(Ri, R) for Ri in Rs])
        dp = np.linalg.norm(ts - t, axis=1)
        mad_r = 1.4826 * np.median(np.abs(dr[mask] - np.median(dr[mask])))
        mad_p = 1.4826 * np.median(np.abs(dp[mask] - np.median(dp[mask])))
        new_mask = (dr <= max(min_rot_deg, np.median(dr[mask]) + k_mad * mad_r)) & (
            dp <= max(min_pos_m, np.median(dp[mask]) + k_mad * mad_p)
        )
        if not new_mask.any():
            new_mask = dr == dr.min()
        R = chordal_mean(Rs[new_mask], w[new_mask])
        t = np.average(ts[new_mask], axis=0, weights=w[new_mask])
        if np.array_equal(new_mask, mask):
            mask = new_mask
            break
        mask = new_mask
    return R, t, mask


def measure_rig(
    rig: Rig,
    trackings: Iterable[Tracking],
    min_frames: int = 5,
    min_reliability: float = 0.3,
) -> tuple[Rig, dict[str, ElementEstimate]]:
    """Estimate every unknown element's ``T_MCS←element`` from tracked frames.

    ``trackings`` are the tracker outputs of frames of one rig (a rig pose solved from the
    known elements plus observations). Observations with reliability below
    ``min_reliability`` are ignored. Raises :class:`InputError` naming an element seen in
    fewer than ``min_frames`` usable frames. Returns the rig with those elements known, and
    the per-element estimates.
    """
    unknown = {e.name for e in rig.elements if not e.known}
    if not unknown:
        return rig, {}
    samples: dict[str, list[tuple[np.ndarray, np.ndarray, float]]] = {n: [] for n in unknown}
    for tk in trackings:
        rp = tk.rig_pose
        if rp is None or rp.rig != rig.name:
            continue
        if any(name in unknown for name in rp.elements):
            continue  # a rig pose that used an unknown element cannot measure it
        R_mc, t_mc = geometry.invert(rp.R, rp.t)
        for o in tk.observations:
            if o.element in unknown and o.reliability >= min_reliability:
                R, t = geometry.compose(R_mc, t_mc, o.R, o.t)
                samples[o.element].append((R, t, o.reliability * rp.reliability))
    estimates: dict[str, ElementEstimate] = {}
    out = rig
    for name in sorted(unknown):
        s = samples[name]
        if len(s) < min_frames:
            raise InputError(
                f"rig {rig.name!r}: element {name!r} seen together with a known element in "
                f"{len(s)} usable frame(s); need at least {min_frames}"
            )
        Rs = np.array([x[0] for x in s])
        ts = np.array([x[1] for x in s])
        w = np.array([max(x[2], 1e-3) for x in s])
        R, t, mask = average_poses(Rs, ts, w)
        dr = [geometry.rotation_error_deg_matrices(Ri, R) for Ri in Rs[mask]]
        dp = np.linalg.norm(ts[mask] - t, axis=1)
        estimates[name] = ElementEstimate(
            name,
            R,
            t,
            len(s),
            int(mask.sum()),
            float(np.sqrt(np.mean(np.square(dr)))),
            float(np.sqrt(np.mean(dp**2))),
        )
        out = out.with_element(replace(rig.element(name), R=R, t=t, known=True))
    return out, estimates
