"""Plugins add their own flags to host sub-commands (``watchpose_add_arguments``) and map
them to config keys (``watchpose_config_overrides``); the host spells none of them."""

from __future__ import annotations

import argparse
import logging

import pytest

from edge.cli.app import UsageError, build_parser, subcommands
from edge.cli.common import load_config
from edge.errors import ConfigError
from edge.host.hookspecs import hookimpl
from edge.host.registry import PluginHost


class FpsFlag:
    """An in-process plugin: ``--fixture-fps`` on ``collect`` and ``config show`` sets the
    replay camera's frame rate."""

    def __init__(self, key: str = "camera.replay.fps") -> None:
        self.key = key
        self.commands: list[str] = []

    @hookimpl
    def watchpose_add_arguments(self, command: str, parser: argparse.ArgumentParser) -> None:
        self.commands.append(command)
        if command in ("collect", "config show"):
            parser.add_argument_group("fixture").add_argument("--fixture-fps", type=float)

    @hookimpl
    def watchpose_config_overrides(self, command: str, args: argparse.Namespace) -> dict:
        if command not in ("collect", "config show"):
            return {}
        return {self.key: args.fixture_fps}


def _parse(host: PluginHost, *argv: str) -> argparse.Namespace:
    return build_parser(host).parse_args(list(argv))


def _help(host: PluginHost, command: str) -> str:
    return dict(subcommands(build_parser(host)))[command].format_help()


def test_a_plugin_flag_becomes_a_config_override() -> None:
    plugin = FpsFlag()
    host = PluginHost(entry_points=False)
    host.register(plugin, "fps-flag")
    args = _parse(host, "config", "show", "--camera", "replay", "--fixture-fps", "12.5")
    assert args.command_name == "config show"
    assert load_config(args).options("camera", "replay") == {"fps": 12.5}
    # flags given on the command line beat the config file and --set
    args = _parse(host, "collect", "--set", "camera.replay.fps=3", "--fixture-fps", "7")
    assert load_config(args).options("camera", "replay") == {"fps": 7.0}
    # not given: nothing set (None is skipped)
    assert load_config(_parse(host, "collect")).options("camera", "replay") == {}
    # every sub-command was offered, nested ones by their full name
    assert {"collect", "calibrate-object", "config", "config show", "track"} <= set(plugin.commands)
    assert "--fixture-fps" in _help(host, "collect")
    assert "--fixture-fps" not in _help(host, "track")
    # unrecognised on a command it was not added to: one line naming the command
    with pytest.raises(UsageError, match=r"^track: unrecognized arguments: --fixture-fps 2"):
        _parse(host, "track", "x.png", "--fixture-fps", "2")


def test_two_plugins_disagreeing_on_a_key_is_one_config_error() -> None:
    class Other(FpsFlag):
        @hookimpl
        def watchpose_add_arguments(self, command, parser) -> None:
            if command == "collect":
                parser.add_argument("--other-fps", type=float)

        @hookimpl
        def watchpose_config_overrides(self, command, args) -> dict:
            return {self.key: args.other_fps} if command == "collect" else {}

    host = PluginHost(entry_points=False)
    host.register(FpsFlag(), "fps-flag")
    host.register(Other(), "other")
    same = _parse(host, "collect", "--fixture-fps", "5", "--other-fps", "5")
    assert load_config(same).options("camera", "replay") == {"fps": 5.0}
    args = _parse(host, "collect", "--fixture-fps", "5", "--other-fps", "6")
    with pytest.raises(ConfigError, match="camera.replay.fps: plugin .* sets .* plugin .* sets"):
        load_config(args)


def test_a_flag_that_collides_with_the_hosts_is_that_plugins_failure(caplog) -> None:
    class Clash:
        @hookimpl
        def watchpose_add_arguments(self, command, parser) -> None:
            if command == "collect":
                parser.add_argument("--rho", help="not the host's")

    host = PluginHost(entry_points=False)
    host.register(Clash(), "clash")
    with caplog.at_level(logging.ERROR, logger="watchpose"):
        args = _parse(host, "collect", "--rho", "0.4")
    assert args.rho == 0.4  # the host's flag (type=float) is untouched
    assert "plugin 'clash' raised in watchpose_add_arguments" in caplog.text


def test_the_simulator_owns_its_flags(monkeypatch) -> None:
    host = PluginHost()
    if "sim" not in host.available("camera"):
        pytest.skip("sim plugin not installed")
    args = _parse(host, "collect", "--scene", "narrow-bay", "--trajectory", "random")
    assert load_config(args).options("camera", "sim") == {
        "scene": "narrow-bay",
        "trajectory": "random",
    }
    args = _parse(host, "calibrate-object", "--from-sim", "pump-room", "--click-noise-px", "0.5")
    cfg = load_config(args)
    assert cfg.session.camera == "sim"
    assert cfg.options("camera", "sim") == {
        "scene": "pump-room",
        "reference_clicks": True,
        "click_noise_px": 0.5,
    }
    assert "--scene" in _help(host, "collect") and "--from-sim" in _help(host, "calibrate-object")
    # excluded by the allow-list: the flags are gone
    monkeypatch.setenv("WATCHPOSE_LOAD_PLUGINS", "replay,aruco")
    without = PluginHost()
    for command, flag in (("collect", "--scene"), ("calibrate-object", "--from-sim")):
        assert flag not in _help(without, command)
    with pytest.raises(UsageError, match="unrecognized arguments: --scene narrow-bay"):
        _parse(without, "collect", "--scene", "narrow-bay")
