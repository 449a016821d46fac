"""Issue 9: what ``--help`` and ``watchpose plugins`` show a person — plain text, whole
sentences, names that exist."""

from __future__ import annotations

import re

import pytest

from edge.cli.app import build_parser, subcommands
from edge.host.registry import PluginHost
from edge.host.text import first_sentence, plain_text
from plugins.sim.scene import builtin_scenes

HELP = {name: parser.format_help() for name, parser in subcommands(build_parser())}
HELP["watchpose"] = build_parser().format_help()


@pytest.mark.parametrize("command", sorted(HELP))
def test_help_is_plain_text(command):
    """No reStructuredText from the docstrings the help pages are made of."""
    text = HELP[command]
    assert "``" not in text
    assert not re.search(r":(class|func|mod|meth|data|attr):`", text), text


def test_calibrate_object_help_names_the_views_flag_plainly():
    assert "* --views FILE — a JSON list of views" in HELP["calibrate-object"]


def test_plugin_summaries_are_whole_plain_sentences():
    entries = PluginHost().describe()
    summaries = [p for e in entries for p in e["provides"] if p["kind"] == "marker_family"]
    assert {p["name"] for p in summaries} >= {"aruco", "nested-aruco", "apriltag", "artoolkit"}
    for p in summaries:
        text = p["summary"]
        assert text.endswith("."), text  # never cut in the middle of a sentence
        assert "``" not in text and "\n" not in text
    aruco = next(p for p in summaries if p["name"] == "aruco")
    assert aruco["summary"] == (
        "OpenCV ArUco markers: aruco:<DICT_NAME> (any predefined dictionary) or aruco:file:PATH."
    )


def test_first_sentence_keeps_abbreviations_and_decimals():
    doc = """Shell radii, e.g. 0.5 m or 1.5 m, in ``metres``. More text.

    Second paragraph."""
    assert first_sentence(doc) == "Shell radii, e.g. 0.5 m or 1.5 m, in metres."
    assert plain_text(":class:`edge.types.Frame` and ``x``") == "edge.types.Frame and x"


def test_scene_names_in_help_are_real_scenes():
    """The sim plugin's flags list the built-in scenes, and every scene a help page names
    (``scene=NAME``, ``--scene NAME``, ``--from-sim NAME``) exists."""
    scenes = set(builtin_scenes())
    assert scenes == {"pump-room", "pump-plinth", "narrow-bay"}
    for command in ("collect", "config show"):
        assert f"built-in scene ({', '.join(builtin_scenes())})" in " ".join(HELP[command].split())
    named = set()
    for text in HELP.values():
        flat = " ".join(text.split())
        named |= set(re.findall(r"(?:scene=|--scene |--from-sim )([a-z][a-z0-9-]+)", flat))
    assert named <= scenes | {"name"}, named - scenes


def test_every_option_states_its_default():
    """An option with a default says what it is in its help (host and plugin commands)."""
    import argparse

    missing = []
    for name, parser in [("watchpose", build_parser()), *subcommands(build_parser())]:
        for a in parser._actions:
            d = a.default
            if (
                not a.option_strings
                or a.help == argparse.SUPPRESS
                or isinstance(a, argparse._SubParsersAction)
            ):
                continue
            if d is None or d is False or d is argparse.SUPPRESS or d in ([], ""):
                continue
            if "default" not in (a.help or ""):
                missing.append(f"{name} {a.option_strings[-1]}")
    assert not missing, missing


def test_coverage_shows_its_dataset_as_required():
    assert HELP["coverage"].startswith("usage: watchpose coverage [-h] DATASET ")
    assert "[DATASET]" not in HELP["coverage"] and "[dataset]" not in HELP["coverage"]


def test_registry_path_is_in_the_help():
    assert "~/.local/share/watchpose/models" in re.sub(r"\s+", " ", HELP["new-object"])
    assert "~/.local/share/watchpose/models" in re.sub(r"\s+", " ", HELP["models"])
