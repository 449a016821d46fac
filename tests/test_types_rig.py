"""Data types and rig files: conversions, scaling, and clear errors on bad files."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from edge import geometry
from edge.errors import ConfigError
from edge.rig import Rig, nestmarker, square_corners
from edge.types import Intrinsics


def test_intrinsics_scaling_matches_projection():
    """A point projected at 1280×720 and at 640×360 lands at the same relative place."""
    K = Intrinsics.from_fov(1280, 720, 70)
    half = K.scaled(640, 360)
    X = np.array([[0.1, -0.05, 1.0]])
    u1, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K.K, K.dist)
    u2, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), half.K, half.dist)
    # pixel centres: u_half = (u + 0.5) / 2 - 0.5
    np.testing.assert_allclose(u2.ravel(), (u1.ravel() + 0.5) / 2 - 0.5, atol=1e-9)
    assert half.size == (640, 360)


def test_intrinsics_json_and_opencv_yaml(tmp_path):
    K = Intrinsics.from_fov(1024, 768, 62)
    K.save(tmp_path / "i.json")
    assert np.array_equal(Intrinsics.load(tmp_path / "i.json").K, K.K)
    fs = cv2.FileStorage(str(tmp_path / "i.yaml"), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", K.K)
    fs.write("distortion_coefficients", np.array([0.1, -0.01, 0, 0, 0.0]))
    fs.write("image_width", 1024)
    fs.write("image_height", 768)
    fs.release()
    y = Intrinsics.load(tmp_path / "i.yaml")
    np.testing.assert_allclose(y.K, K.K)
    assert y.dist[0] == pytest.approx(0.1) and y.size == (1024, 768)
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="bad.json: cannot read intrinsics JSON"):
        Intrinsics.load(tmp_path / "bad.json")


def test_rig_round_trip_and_corners(tmp_path):
    rig = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 3)
    extra = Rig.from_dict(
        {
            "elements": [
                {
                    "name": "x",
                    "family": "aruco:DICT_4X4_50",
                    "id": 9,
                    "size_m": 0.04,
                    "position_m": [0.2, 0.0, 0.0],
                    "rvec": [0.0, 0.0, np.pi / 2],
                }
            ]
        }
    ).elements[0]
    rig = Rig(rig.name, (*rig.elements, extra))
    rig.save(tmp_path / "rig.json")
    back = Rig.load(tmp_path / "rig.json")
    assert [e.name for e in back.elements] == ["big", "small", "x"]
    assert back.element("small").parent == "big"
    np.testing.assert_allclose(
        back.element("x").R, geometry.rodrigues([0, 0, np.pi / 2]), atol=1e-12
    )
    c = back.element("x").corners_mcs()
    # rotated 90° about z: the element's TL corner (-s/2, s/2) goes to (-s/2, -s/2) + offset
    np.testing.assert_allclose(c[0], [0.2 - 0.02, -0.02, 0.0], atol=1e-12)
    np.testing.assert_allclose(square_corners(0.1)[2], [0.05, -0.05, 0])  # BR
    assert back.find("aruco:DICT_4X4_50", 9).name == "x"


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (
            {"elements": [{"name": "a", "family": "aruco", "id": 1}]},
            "element 0: missing key 'size_m'",
        ),
        (
            {"elements": [{"name": "a", "family": "aruco", "id": 1, "size_m": 0.1, "colour": 1}]},
            "element 0: unknown key 'colour'",
        ),
        (
            {"elements": [{"name": "a", "family": "aruco", "id": 1, "size_m": -1}]},
            "size_m must be a positive",
        ),
        (
            {"elements": [{"name": "a", "family": "f", "id": 1, "size_m": 0.1, "parent": "zz"}]},
            "names parent 'zz', which is not in the rig",
        ),
        ({"name": "r"}, "a rig needs an 'elements' list"),
    ],
)
def test_rig_errors_are_one_clear_line(tmp_path, data, message):
    p = tmp_path / "r.json"
    p.write_text(json.dumps(data))
    with pytest.raises(ConfigError) as err:
        Rig.load(p)
    assert message in str(err.value)


def test_rig_file_not_json(tmp_path):
    p = tmp_path / "r.json"
    p.write_text("[[[")
    with pytest.raises(ConfigError, match=r"r.json: not valid JSON"):
        Rig.load(p)
