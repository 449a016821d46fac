"""Issue 9: ``watchpose coverage`` — ``--json`` like every other command's, and a picture
that draws what its coverage is a share of."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import write_tiny_dataset

from edge.cli import coverage as coverage_cmd
from edge.cli import main
from edge.cli.app import build_parser, subcommands
from edge.collection.balls import RegionSpec

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cov") / "ds"
    write_tiny_dataset(out)
    return out


@pytest.mark.parametrize(
    "json_args", [[], ["--json"], ["--json", "-"]], ids=["default", "--json", "--json -"]
)
def test_json_goes_to_stdout(json_args, dataset, tmp_path, capsys):
    picture = tmp_path / "c.png"
    assert main(["coverage", str(dataset), "--out", str(picture), *json_args]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["samples"] == 2 and figures["picture"] == str(picture)


def test_json_file_and_the_folder_after_json(dataset, tmp_path, capsys):
    target = tmp_path / "c.json"
    picture = str(tmp_path / "c.png")
    assert main(["coverage", str(dataset), "--out", picture, "--json", str(target)]) == 0
    assert capsys.readouterr().out == "" and target.read_text().endswith("}\n")
    # `coverage --json DATASET`: argparse hands the folder to --json; it means stdout
    assert main(["coverage", "--json", str(dataset), "--out", picture]) == 0
    assert json.loads(capsys.readouterr().out)["samples"] == 2


def _yellow(img: np.ndarray) -> np.ndarray:
    b, g, r = (img[..., i].astype(int) for i in range(3))
    return (r > 200) & (g > 170) & (b < 80)


def test_picture_draws_the_edge_of_the_region(dataset, tmp_path, capsys):
    """The reachable region's edge is a yellow line in every view; the whole sphere has
    none (the default region of this dataset is the upper hemisphere)."""
    pictures = {}
    for region in ("upper", "full"):
        out = tmp_path / f"{region}.png"
        assert main(["coverage", str(dataset), "--out", str(out), "--region", region]) == 0
        pictures[region] = cv2.imread(str(out))
    capsys.readouterr()
    size, top = 260, coverage_cmd.HEAD_H
    for j in range(len(coverage_cmd.VIEWS)):
        x0 = coverage_cmd.LABEL_W + j * size
        cell = pictures["upper"][top : top + size, x0 : x0 + size]
        assert _yellow(cell).sum() > 100, coverage_cmd.VIEWS[j][0]
    assert _yellow(pictures["full"]).sum() == 0


def test_legend_help_and_readme_name_the_same_things():
    helps = dict(subcommands(build_parser()))
    help_text = " ".join(helps["coverage"].format_help().split())
    legend = " ".join(coverage_cmd.LEGEND)
    for words in ("red dots", "grey dots", "yellow line"):
        assert words in legend and words in help_text
    assert "white" not in legend
    demo = tomllib.loads((ROOT / "configs" / "demo.toml").read_text())["collect"]
    region = RegionSpec(demo["region"], tuple(demo["region_axis"]), demo["region_half_angle_deg"])
    assert coverage_cmd.region_words(region) == "65° cone around [0, -1, 1.2]"
