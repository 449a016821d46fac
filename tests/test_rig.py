"""Rigs: file errors, measuring unknown elements (robust SE(3) average), tracking with extras."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge import geometry
from edge.errors import ConfigError, InputError
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.markers.measure import average_poses, measure_rig
from edge.markers.synth import add_noise, look_at_pose, render_elements
from edge.markers.tracking import Detection, RigTracker
from edge.rig import Rig, RigElement, nestmarker
from edge.types import Frame, Intrinsics

INTR = Intrinsics.from_fov(1024, 768, 65.0)
EXTRA_R = geometry.rodrigues(np.array([0.0, 0.0, 0.4]))
EXTRA_T = np.array([0.16, -0.05, 0.0])


def rig_with_extra(known: bool) -> Rig:
    base = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 0)
    extra = RigElement(
        "extra",
        "aruco:DICT_4X4_50",
        5,
        0.04,
        R=EXTRA_R if known else np.eye(3),
        t=EXTRA_T if known else np.zeros(3),
        known=known,
    )
    return Rig(base.name, (*base.elements, extra))


def test_rig_file_with_unknown_family_is_one_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "rig.json"
    path.write_text(
        json.dumps({"elements": [{"name": "a", "family": "qrcode:v1", "id": 1, "size_m": 0.05}]})
    )
    host = PluginHost(load=["aruco"])
    ctx = PluginContext(host=host, rig=Rig.load(path))
    with pytest.raises(ConfigError, match="family 'qrcode:v1'"):
        host.create("tracker", "aruco", ctx, {})
    with pytest.raises(ConfigError, match="no marker family 'qrcode'"):
        host.marker_family("qrcode:v1")


def test_rig_file_with_unknown_key_is_one_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "rig.json"
    path.write_text(
        json.dumps(
            {"elements": [{"name": "a", "family": "aruco", "id": 1, "size_m": 0.05, "pos": [0]}]}
        )
    )
    with pytest.raises(ConfigError, match="unknown key 'pos'"):
        Rig.load(path)


def test_average_poses_rejects_flips_and_outliers() -> None:
    rng = np.random.default_rng(4)
    R0 = geometry.rodrigues(np.array([0.3, -0.2, 1.0]))
    t0 = np.array([0.2, 0.1, 0.0])
    Rs, ts = [], []
    for i in range(60):
        if i % 4 == 0:  # a quarter are flipped / misdetected
            Rs.append(geometry.rodrigues(rng.normal(0, 0.5, 3)) @ R0)
            ts.append(t0 + rng.normal(0, 0.05, 3))
        else:
            Rs.append(geometry.rodrigues(rng.normal(0, 0.005, 3)) @ R0)
            ts.append(t0 + rng.normal(0, 0.0005, 3))
    R, t, mask = average_poses(np.array(Rs), np.array(ts))
    assert geometry.rotation_error_deg_matrices(R, R0) < 0.2
    assert np.linalg.norm(t - t0) < 0.0005
    assert mask.sum() >= 40 and not mask[::4].any()
    naive_t = np.mean(ts, axis=0)
    assert np.linalg.norm(naive_t - t0) > np.linalg.norm(t - t0)


def test_measure_extra_element_from_rendered_frames_and_save(tmp_path: Path) -> None:
    """Frames rendered with the true extra pose, tracked with the extra unknown: the measured
    pose is within 1.5 mm / 0.5° and the written rig file then tracks the extra jointly."""
    host = PluginHost(load=["aruco"])
    truth = rig_with_extra(known=True)
    unknown = rig_with_extra(known=False)
    ctx = PluginContext(host=host, rig=unknown)
    tracker = host.create("tracker", "aruco", ctx, {})
    rng = np.random.default_rng(8)
    trackings = []
    for i in range(14):
        R, t = look_at_pose(
            float(rng.uniform(0.4, 0.7)),
            float(rng.uniform(10, 40)),
            azimuth_deg=float(rng.uniform(0, 360)),
            target=np.array([0.08, -0.02, 0.0]),
        )
        img = render_elements(
            truth.elements, lambda e, k: host.marker_family(e.family).artwork(e, k), R, t, INTR
        )
        trackings.append(tracker.track(Frame(add_noise(img, 2.0, rng), i, INTR, "t", i)))
    measured, est = measure_rig(unknown, trackings)
    e = measured.element("extra")
    assert e.known
    assert np.linalg.norm(e.t - EXTRA_T) < 0.0015, est["extra"]
    assert geometry.rotation_error_deg_matrices(e.R, EXTRA_R) < 0.5
    path = tmp_path / "measured.json"
    measured.save(path)
    again = Rig.load(path)
    assert again.element("extra").known
    # the completed rig: the extra now takes part in the joint pose
    R, t = look_at_pose(0.5, 20.0, azimuth_deg=10.0)
    dets = [
        Detection(
            el.family,
            el.marker_id,
            cv2.projectPoints(el.corners_mcs(), cv2.Rodrigues(R)[0], t, INTR.K, INTR.dist)[
                0
            ].reshape(4, 2),
        )
        for el in truth.elements
    ]
    tk = RigTracker(again, "t").update(dets, INTR)
    assert set(tk.rig_pose.elements) == {"big", "small", "extra"}


def test_measure_needs_enough_frames() -> None:
    with pytest.raises(InputError, match="'extra' seen together .* in 0 usable frame"):
        measure_rig(rig_with_extra(known=False), [])


def test_extra_marker_keeps_tracking_when_the_nestmarker_is_occluded() -> None:
    rig = rig_with_extra(known=True)
    R, t = look_at_pose(0.6, 25.0, azimuth_deg=200.0)
    extra = rig.element("extra")
    px = cv2.projectPoints(extra.corners_mcs(), cv2.Rodrigues(R)[0], t, INTR.K, INTR.dist)[0]
    tk = RigTracker(rig, "t").update([Detection(extra.family, 5, px.reshape(4, 2))], INTR)
    assert tk.rig_pose is not None and tk.rig_pose.elements == ("extra",)
    assert geometry.translation_error(tk.rig_pose.t, t) < 1e-6
