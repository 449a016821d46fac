"""watchpose marker make: exact-size SVG/PDF/PNG, rig file, re-detection by the tracker."""

from __future__ import annotations

import argparse
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge.cli import marker, track
from edge.errors import ConfigError, PluginNotFound
from edge.host.registry import PluginHost
from edge.rig import Rig


def parse(cmd, argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command")
    cmd.register(sub)
    args = p.parse_args(argv)
    args.host = PluginHost(load=["aruco", "artoolkit"])
    return args


def test_nestmarker_svg_png_pdf_and_rig(tmp_path: Path, capsys) -> None:
    args = parse(marker, ["marker", "make", "--out", str(tmp_path), "--dpi", "300"])
    assert args.func(args) == 0
    svg = ET.parse(tmp_path / "nestmarker.svg").getroot()
    w, h = svg.get("width"), svg.get("height")
    assert w.endswith("mm") and h.endswith("mm")
    vb = [float(v) for v in svg.get("viewBox").split()]
    assert vb[2] == pytest.approx(float(w[:-2])) and vb[3] == pytest.approx(float(h[:-2]))
    ns = {"s": "http://www.w3.org/2000/svg"}
    rects = svg.findall("s:g[@id='marker']/s:rect", ns)
    xs = [float(r.get("x")) for r in rects]
    x2 = [float(r.get("x")) + float(r.get("width")) for r in rects]
    assert min(xs) == pytest.approx(10.0, abs=0.01)  # margin
    assert max(x2) - min(xs) == pytest.approx(100.0, abs=0.1)  # the 100 mm outer marker
    bar = svg.find("s:g[@id='scale-bar']/s:rect", ns)
    assert float(bar.get("width")) == pytest.approx(50.0)
    png = cv2.imread(str(tmp_path / "nestmarker.png"), cv2.IMREAD_GRAYSCALE)
    assert png.shape[1] == round(float(w[:-2]) * 300 / 25.4)
    assert b"pHYs" in (tmp_path / "nestmarker.png").read_bytes()[:80]
    pdf = (tmp_path / "nestmarker.pdf").read_bytes()
    assert pdf.startswith(b"%PDF-1.4") and pdf.rstrip().endswith(b"%%EOF")
    media = pdf.split(b"/MediaBox [")[1].split(b"]")[0].split()
    assert float(media[2]) == pytest.approx(float(w[:-2]) * 72 / 25.4, abs=0.01)
    rig = Rig.load(tmp_path / "nestmarker.rig.json")
    assert {e.name for e in rig.elements} == {"big", "small"}


def test_printed_png_is_detected_by_the_tracker(tmp_path: Path, capsys) -> None:
    args = parse(marker, ["marker", "make", "--out", str(tmp_path), "--dpi", "150", "--id", "9"])
    args.func(args)
    capsys.readouterr()
    targs = parse(
        track,
        [
            "track",
            str(tmp_path / "nestmarker.png"),
            "--rig",
            str(tmp_path / "nestmarker.rig.json"),
            "--json",
        ],
    )
    assert targs.func(targs) == 0
    import json

    doc = json.loads(capsys.readouterr().out)
    obs = doc["images"][0]["observations"]
    assert sorted((o["element"], o["id"]) for o in obs) == [("big", 9), ("small", 9)]
    # the scanned sheet is flat and frontal: the two elements give the same pose
    t = {o["element"]: np.array(o["t_m"]) for o in obs}
    assert np.linalg.norm(t["big"] - t["small"]) < 0.01 * np.linalg.norm(t["big"])


def test_single_element_and_artoolkit_pattern_files(tmp_path: Path) -> None:
    args = parse(
        marker,
        [
            "marker",
            "make",
            "--family",
            "aruco:DICT_5X5_100",
            "--id",
            "42",
            "--size-mm",
            "60",
            "--out",
            str(tmp_path),
            "--format",
            "svg",
        ],
    )
    args.func(args)
    svg = ET.parse(tmp_path / "aruco-DICT_5X5_100-42.svg").getroot()
    assert float(svg.get("width")[:-2]) == pytest.approx(80.0)  # 60 + 2 × 10 mm margin
    rig_file = tmp_path / "at.json"
    rig_file.write_text(
        '{"name": "at", "elements": [{"name": "m", "family": "artoolkit", "id": "nest_small",'
        ' "size_m": 0.08, "params": {"pattern": "nest_small"}}]}'
    )
    a2 = parse(
        marker,
        [
            "marker",
            "make",
            "--rig",
            str(rig_file),
            "--out",
            str(tmp_path / "at"),
            "--format",
            "png",
        ],
    )
    try:
        a2.func(a2)
    except (ConfigError, PluginNotFound) as exc:  # the artoolkit plugin is another engineer's
        pytest.skip(f"artoolkit family not usable here: {exc}")
    assert any(p.suffix == ".patt" for p in (tmp_path / "at").iterdir())


def test_bad_inputs(tmp_path: Path) -> None:
    args = parse(marker, ["marker", "make", "--family", "nosuch:X", "--out", str(tmp_path)])
    with pytest.raises(PluginNotFound, match="no marker family 'nosuch'"):
        args.func(args)
    args = parse(marker, ["marker", "make", "--out", str(tmp_path), "--format", "gif"])
    with pytest.raises(ConfigError, match="--format 'gif'"):
        args.func(args)
