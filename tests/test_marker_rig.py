"""``watchpose marker rig``: a one-element rig file in one line, and its errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from edge.cli import main
from edge.rig import Rig


@pytest.fixture(autouse=True)
def _two_plugins(monkeypatch: pytest.MonkeyPatch) -> None:
    """The CLI as users run it, with only the marker families these tests use loaded
    (loading every plugin costs seconds per call)."""
    monkeypatch.setenv("WATCHPOSE_LOAD_PLUGINS", "aruco,artoolkit")


def test_artoolkit_pattern_rig(tmp_path: Path, shared_data: Path, capsys) -> None:
    patt = shared_data / "real-markers/artoolkitx_patt/hiro.patt"
    out = tmp_path / "hiro.json"
    assert (
        main(
            ["marker", "rig", "--family", f"artoolkit:{patt}", "--size-mm", "80", "--out", str(out)]
        )
        == 0
    )
    assert "hiro" in capsys.readouterr().out
    rig = Rig.load(out)
    (e,) = rig.elements
    assert (e.name, e.family, e.marker_id, e.size_m) == ("marker", "artoolkit", "hiro", 0.08)
    assert Path(e.params["pattern"]) == patt.resolve()
    assert rig.name == "artoolkit-hiro"
    assert e.known and not e.t.any()


def test_builtin_pattern_and_other_families(tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    assert (
        main(
            [
                "marker",
                "rig",
                "--family",
                "artoolkit:nest_small",
                "--size-mm",
                "40",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert Rig.load(out).elements[0].params == {"pattern": "nest_small"}
    assert (
        main(
            [
                "marker",
                "rig",
                "--family",
                "aruco:DICT_4X4_50",
                "--id",
                "7",
                "--size-mm",
                "50",
                "--name",
                "tool",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    rig = Rig.load(out)
    e = rig.elements[0]
    assert (rig.name, e.family, e.marker_id, e.size_m) == ("tool", "aruco:DICT_4X4_50", 7, 0.05)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--family", "nosuch:X", "--size-mm", "50"], "no marker family 'nosuch'"),
        (["--family", "artoolkit:missing.patt", "--size-mm", "50"], "missing.patt"),
        (["--family", "artoolkit", "--size-mm", "50"], "needs its pattern"),
        (["--family", "aruco:DICT_4X4_50", "--size-mm", "0"], "--size-mm must be positive"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys, args, message) -> None:
    out = tmp_path / "r.json"
    assert main(["marker", "rig", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
    assert not out.exists()
