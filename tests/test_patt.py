"""ARToolKit .patt and camera-parameter file I/O, on the real files in ../shared."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from edge.errors import ConfigError
from plugins.artoolkit.camparam import load_camera_param, read_arparam
from plugins.artoolkit.patt import Pattern, dumps_patt, load_patt, loads_patt, save_patt

REAL_PATTS = [
    "artoolkitx_patt/hiro.patt",
    "artoolkitx_patt/kanji.patt",
    "nyartoolkit_hiro/patt.hiro",
]


@pytest.mark.parametrize("rel", REAL_PATTS)
def test_real_patt_round_trip_byte_for_byte(shared_data: Path, rel: str, tmp_path: Path) -> None:
    src = shared_data / "real-markers" / rel
    p = load_patt(src)
    assert p.size == 16
    assert p.rotations.shape == (4, 3, 16, 16)
    out = tmp_path / "copy.patt"
    save_patt(p, out)
    assert out.read_bytes() == src.read_bytes()


@pytest.mark.parametrize("rel", REAL_PATTS[:2])
def test_real_patt_orientations_are_ccw_quarter_turns(shared_data: Path, rel: str) -> None:
    p = load_patt(shared_data / "real-markers" / rel)
    for h in range(4):
        np.testing.assert_array_equal(p.rotations[h], np.rot90(p.rotations[0], h, axes=(1, 2)))
    # the planes are B, G, R and not all equal: the files carry colour
    assert np.any(p.rotations[0, 0] != p.rotations[0, 2])


def test_hiro_upright_has_dark_text_in_lower_half(shared_data: Path) -> None:
    g = load_patt(shared_data / "real-markers/artoolkitx_patt/hiro.patt").upright_gray()
    assert g[9:16].mean() < g[0:7].mean() - 40  # "Hiro" is printed across the lower half


def test_from_upright_round_trip_other_size(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, size=(8, 8, 3), dtype=np.uint8)
    p = Pattern.from_upright("rnd", img)
    np.testing.assert_array_equal(p.upright_bgr(), img)
    save_patt(p, tmp_path / "rnd.patt")
    q = load_patt(tmp_path / "rnd.patt")
    assert q.size == 8 and q.name == "rnd"
    np.testing.assert_array_equal(q.rotations, p.rotations)
    assert dumps_patt(q) == (tmp_path / "rnd.patt").read_text()


def test_truncated_patt_names_file_and_count(tmp_path: Path, shared_data: Path) -> None:
    text = (shared_data / "real-markers/artoolkitx_patt/hiro.patt").read_text()
    bad = tmp_path / "short.patt"
    bad.write_text(" ".join(text.split()[:700]))
    with pytest.raises(ConfigError, match=r"short\.patt.*700 numbers.*768"):
        load_patt(bad)


def test_non_integer_token_names_line(tmp_path: Path) -> None:
    lines = ["".join(f"{v:4d}" for v in range(16)) for _ in range(4 * 3 * 16)]
    lines[37] = lines[37][:-4] + "  x7"
    bad = tmp_path / "word.patt"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError, match=r"word\.patt: line 38: 'x7' is not an integer"):
        load_patt(bad)


def test_value_out_of_range_and_missing_file(tmp_path: Path) -> None:
    vals = ["12"] * 768
    vals[100] = "300"
    with pytest.raises(ConfigError, match=r"value 300 is outside 0\.\.255"):
        loads_patt(" ".join(vals), source="mem")
    with pytest.raises(ConfigError, match=r"nope\.patt: cannot read"):
        load_patt(tmp_path / "nope.patt")
    binary = tmp_path / "bin.patt"
    binary.write_bytes(b"\x89PNG\x00\xff")
    with pytest.raises(ConfigError, match=r"bin\.patt: not a text \.patt file"):
        load_patt(binary)
    with pytest.raises(ConfigError, match="empty"):
        loads_patt("  \n", source="mem")


def test_camera_para4(shared_data: Path) -> None:
    path = shared_data / "real-markers/nyartoolkit_hiro/camera_para4.dat"
    param = read_arparam(path)
    assert (param.xsize, param.ysize, param.dist_function_version) == (640, 480, 4)
    intr = load_camera_param(path)
    k1, k2, p1, p2, fx, fy, cx, cy, s = param.dist_factor
    np.testing.assert_allclose(intr.K, [[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    np.testing.assert_allclose(intr.dist[:4], [k1, k2, p1, p2])
    # ARToolKit's ideal projection (mat) has focal fx/s: the same normalised coordinates
    np.testing.assert_allclose(param.mat[0, 0], fx / s, rtol=1e-6)
    half = load_camera_param(path, (320, 240))
    assert half.size == (320, 240)
    np.testing.assert_allclose(half.K[:2], intr.K[:2] / 2)
    np.testing.assert_allclose(half.dist, intr.dist)


def test_camera_param_ideal_to_observed_matches_opencv(shared_data: Path) -> None:
    """arParamIdeal2Observ (version 4, re-implemented from its formula) agrees with
    cv2.projectPoints through the converted intrinsics."""
    import cv2

    param = read_arparam(shared_data / "real-markers/nyartoolkit_hiro/camera_para4.dat")
    intr = param.to_intrinsics()
    k1, k2, p1, p2, fx, fy, cx, cy, s = param.dist_factor
    rng = np.random.default_rng(0)
    ideal = rng.uniform([40, 30], [600, 450], size=(20, 2))
    x = (ideal[:, 0] - cx) * s / fx
    y = (ideal[:, 1] - cy) * s / fy
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2
    ox = (x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)) * fx + cx
    oy = (y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y) * fy + cy
    # ideal pixel -> ray through ARToolKit's ideal camera matrix ``mat``
    rays = np.column_stack(
        [
            (ideal[:, 0] - param.mat[0, 2]) / param.mat[0, 0],
            (ideal[:, 1] - param.mat[1, 2]) / param.mat[1, 1],
            np.ones(20),
        ]
    )
    proj, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), intr.K, intr.dist)
    np.testing.assert_allclose(proj.reshape(-1, 2), np.column_stack([ox, oy]), atol=1e-6)


def test_bad_camera_param_file(tmp_path: Path) -> None:
    bad = tmp_path / "cam.dat"
    bad.write_bytes(b"\x00" * 100)
    with pytest.raises(ConfigError, match=r"cam\.dat: 100 bytes is no ARParam size"):
        read_arparam(bad)
