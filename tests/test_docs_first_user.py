"""Issue 9: what the README and the docs' pictures tell a first user is true."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge.cli.marker import layout, render_png, render_sheet
from edge.host.registry import PluginHost
from edge.rig import Rig, nestmarker
from edge.types import Intrinsics

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def readme_section(title: str) -> str:
    return README.split(title, 1)[1].split("\n#", 1)[0]


def test_readme_documents_the_intrinsics_file(tmp_path):
    """The JSON example loads as it is, and an OpenCV YAML file with the node names the
    README gives loads to the same camera."""
    section = readme_section("### The intrinsics file")
    example = section.split("```json\n", 1)[1].split("```", 1)[0]
    (tmp_path / "i.json").write_text(example)
    intr = Intrinsics.load(tmp_path / "i.json")
    ideal = Intrinsics.from_fov(1024, 768, 65.0)
    assert intr.size == (1024, 768) and np.allclose(intr.K, ideal.K, atol=0.05)
    assert set(intr.to_dict()) <= set(re.findall(r'"(\w+)":', example))
    nodes = ("camera_matrix", "distortion_coefficients", "image_width", "image_height")
    assert all(f"`{n}`" in section for n in nodes)
    fs = cv2.FileStorage(str(tmp_path / "i.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write(nodes[0], intr.K)
    fs.write(nodes[1], np.array([[0.1, -0.05, 0.0, 0.0, 0.0]]))
    fs.write(nodes[2], 1024)
    fs.write(nodes[3], 768)
    fs.release()
    yml = Intrinsics.load(tmp_path / "i.yml")
    assert yml.size == (1024, 768) and np.allclose(yml.K, intr.K)
    assert np.allclose(yml.dist.ravel()[:2], [0.1, -0.05])


def test_readme_names_the_region_the_main_jobs_coverage_is_of():
    """The main job's coverage is a share of the region configs/demo.toml sets (a cone),
    and the README says so."""
    collect = tomllib.loads((ROOT / "configs" / "demo.toml").read_text())["collect"]
    assert collect["region"] == "cone"
    row = next(line for line in README.splitlines() if line.startswith("| the main job"))
    assert f"of the {collect['region_half_angle_deg']:g}° cone region" in row


MARKER_PICTURES = {
    "nestmarker-aruco-0.png": lambda: nestmarker(
        "aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 0
    ),
    "nestmarker-apriltag-0-1.png": lambda: Rig.load(ROOT / "plugins/sim/rigs/apriltag.json"),
}


@pytest.mark.parametrize("name", sorted(MARKER_PICTURES))
def test_marker_pictures_are_what_marker_make_writes(name):
    """Each marker picture in docs/img is ``watchpose marker make --format png --dpi 150``
    of its rig, pixel for pixel: the 50 mm scale bar and the caption included."""
    rig = MARKER_PICTURES[name]()
    host = PluginHost()
    sheet = layout(rig)
    k = 150 / 25.4
    made = render_png(rig, sheet, render_sheet(rig, host, sheet, k), k)
    doc = cv2.imread(str(ROOT / "docs" / "img" / name), cv2.IMREAD_GRAYSCALE)
    made = made if made.ndim == 2 else cv2.cvtColor(made, cv2.COLOR_BGR2GRAY)
    assert doc.shape == made.shape
    assert np.array_equal(doc, made)
    footer = doc[round((sheet.marker_h_mm + 20) * k) :]
    assert (footer < 128).mean() > 0.01  # the scale bar and the caption are there
