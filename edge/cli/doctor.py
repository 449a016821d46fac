"""``watchpose doctor``: checks what a session needs and says what is wrong and how to fix it.

* **cameras** — every camera plugin that can look for its devices (a ``probe()`` on its
  factory: the ``v4l2`` plugin lists /dev/video* from sysfs with names and formats, the
  ``depthai`` plugin lists OAKs), each with whether intrinsics are stored for it;
* **motion sources** — likewise (serial ports for the serial IMUs and gimbals, Sony
  controllers over HID, the OAK's IMU); with ``--motion-source NAME`` the source is
  opened and read for ``--listen`` seconds to see that it answers;
* **disk** — free space where the session writes (``--out``, default the current folder);
* **models** — the registries on the search path (the user registry, then the shipped
  one; ``--registry DIR`` checks one folder instead), each entry's card verified and its
  ONNX model loaded, and the estimator plugins that run them;
* **extras** — OpenCV's V4L2 backend, DepthAI, hidapi.

Each line is ``ok``, ``warn`` or ``FAIL`` with the fix. Exit code 0 when nothing failed,
1 otherwise (a missing device fails: on the device there should be one).
"""

from __future__ import annotations

import argparse
import importlib.util
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edge.camera_store import camera_store_dir, load_camera_intrinsics
from edge.errors import ConfigError, InputError, WatchPoseError
from edge.host import config as config_mod
from edge.host.hookspecs import PluginContext, Subcommands
from edge.host.registry import PluginHost, validate_options


@dataclass
class Check:
    """One finding: ``level`` ok | warn | fail, ``what`` it is about, ``message``, ``fix``."""

    level: str
    what: str
    message: str
    fix: str = ""

    def line(self) -> str:
        tag = {"ok": "ok  ", "warn": "warn", "fail": "FAIL"}[self.level]
        out = f"[{tag}] {self.what}: {self.message}"
        return out + (f"\n       fix: {self.fix}" if self.fix else "")


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "doctor",
        help="check cameras, intrinsics, motion sources, disk and models; say how to fix",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--camera", action="append", metavar="NAME", help="only these camera plugins (repeatable)"
    )
    p.add_argument(
        "--motion-source", metavar="NAME", help="open this motion source and listen to it"
    )
    p.add_argument(
        "--listen", type=float, default=2.0, metavar="S", help="seconds to listen (default 2)"
    )
    p.add_argument("--config", "-c", metavar="FILE", help="TOML config (plugin options)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument(
        "--out",
        default=".",
        metavar="DIR",
        help="where sessions are written (default: the current folder)",
    )
    p.add_argument(
        "--min-free-gb", type=float, default=2.0, help="free space a session needs (default 2 GB)"
    )
    p.add_argument(
        "--registry",
        "--models",
        dest="registry",
        metavar="DIR",
        help="check this model registry instead of the search path (default: the user "
        "registry $WATCHPOSE_HOME/models or ~/.local/share/watchpose/models, then the shipped one)",
    )
    p.set_defaults(func=run)


def _probe(kind: str, name: str, factory: Any) -> list[Check]:
    probe = getattr(factory, "probe", None)
    if not callable(probe):
        return []
    try:
        found = list(probe())
    except WatchPoseError as exc:
        return [Check("fail", f"{kind} {name}", str(exc), getattr(factory, "probe_fix", ""))]
    except Exception as exc:  # a probe must never end the doctor
        return [Check("fail", f"{kind} {name}", f"probe raised {type(exc).__name__}: {exc}")]
    if not found:
        return [
            Check(
                "fail",
                f"{kind} {name}",
                getattr(factory, "probe_missing", "no device found"),
                getattr(factory, "probe_fix", ""),
            )
        ]
    out = []
    for dev in found:
        detail = dev.get("detail", "")
        out.append(
            Check("ok", f"{kind} {name}", f"{dev['device']}" + (f" ({detail})" if detail else ""))
        )
        key = dev.get("key")
        if kind == "camera" and key:
            if load_camera_intrinsics(key) is not None:
                out.append(Check("ok", f"intrinsics {key}", f"stored in {camera_store_dir()}"))
            else:
                out.append(
                    Check(
                        "fail",
                        f"intrinsics {key}",
                        "this camera was never calibrated",
                        f"watchpose marker make --charuco 7x5, print it, then watchpose calibrate-camera "
                        f"--board charuco-7x5-30mm-dict_5x5_100.charuco.json --camera {name} "
                        f"{dev.get('select', '')}".strip(),
                    )
                )
    return out


def check_devices(host: PluginHost, cameras: list[str] | None) -> list[Check]:
    out: list[Check] = []
    for kind in ("camera", "motion_source"):
        for reg in (p.registration for p in host.available(kind).values()):
            if kind == "camera" and cameras and reg.name not in cameras:
                continue
            out += _probe(kind.replace("_", " "), reg.name, reg.factory)
    return out


def check_motion_source_options(host: PluginHost, args: argparse.Namespace) -> None:
    """``--motion-source NAME`` and its ``--set motion_source.NAME.KEY=…`` options are
    known (a ConfigError, one line, otherwise) — checked before the devices are probed,
    which takes seconds and lets drivers talk."""
    name = args.motion_source
    cfg = config_mod.load(args.config, args.overrides, **{"session.motion_source": name})
    factory = host.registration("motion_source", name).factory
    validate_options("motion_source", name, factory, cfg.options("motion_source", name))


def check_listen(host: PluginHost, args: argparse.Namespace) -> list[Check]:
    name = args.motion_source
    cfg = config_mod.load(args.config, args.overrides, **{"session.motion_source": name})
    ctx = PluginContext(host=host, config=cfg.to_dict())
    what = f"motion source {name}"
    try:
        src = host.create("motion_source", name, ctx, cfg.options("motion_source", name))
        src.open()
    except ConfigError:
        raise
    except WatchPoseError as exc:
        return [Check("fail", what, str(exc), "check the port / device and its options")]
    n = 0
    t0 = time.monotonic()
    first = last = None
    try:
        while time.monotonic() - t0 < args.listen:
            s = src.read(0.2)
            if s is not None:
                n += 1
                first = s.t_ns if first is None else first
                last = s.t_ns
    except WatchPoseError as exc:
        return [Check("fail", what, f"failed after {n} samples: {exc}")]
    finally:
        src.close()
    if n < 2 or first is None or last is None:
        return [
            Check(
                "fail",
                what,
                f"opened, but {n} sample(s) in {args.listen:g} s",
                "is the device streaming? baud rate?",
            )
        ]
    rate = (n - 1) / max(1e-9, (last - first) * 1e-9)
    return [Check("ok", what, f"{n} samples in {args.listen:g} s ({rate:.0f} Hz on its clock)")]


def check_disk(out: str, min_free_gb: float) -> Check:
    p = Path(out)
    while not p.exists() and p != p.parent:
        p = p.parent
    free = shutil.disk_usage(p).free / 1e9
    if free < min_free_gb:
        return Check(
            "fail",
            f"disk {p}",
            f"{free:.1f} GB free, a session needs {min_free_gb:g} GB",
            "free space or --out elsewhere",
        )
    return Check("ok", f"disk {p}", f"{free:.1f} GB free")


def check_models(host: PluginHost, registry: str | None) -> list[Check]:
    from edge.localization import registry_search_path, scan_registry

    out = []
    estimators = sorted(host.available("estimator"))
    found = 0
    for kind, root in registry_search_path(registry):
        what = f"registry ({kind})"
        if not root.is_dir():
            level = "fail" if kind == "given" else "ok"
            note = "no such folder" if kind == "given" else "no entry yet (new-object adds them)"
            out.append(Check(level, what, f"{root}: {note}"))
            continue
        try:
            cards = scan_registry(root, kind)
        except InputError as exc:
            out.append(Check("fail", what, str(exc), "watchpose models remove NAME, or restore it"))
            continue
        for oid, card in sorted(cards.items()):
            if card.model_path is None:  # a map-only entry
                continue
            try:
                import onnxruntime as ort

                ort.InferenceSession(str(card.model_path), providers=["CPUExecutionProvider"])
            except Exception as exc:
                out.append(Check("fail", f"model {oid}", f"{card.model_path}: cannot load: {exc}"))
        found += len(cards)
        names = ", ".join(sorted(cards)) or "(empty)"
        out.append(Check("ok", what, f"{root}: {len(cards)} model(s): {names}"))
    if not found:
        out.append(
            Check(
                "warn",
                "models",
                "no pose model on the registry path (collection works without one)",
                "watchpose new-object NAME trains and registers one",
            )
        )
    if not estimators:
        out.append(
            Check(
                "warn", "estimators", "no pose-estimator plugin installed (live localisation off)"
            )
        )
    else:
        out.append(Check("ok", "estimators", ", ".join(estimators)))
    return out


def check_extras() -> list[Check]:
    import cv2

    out = []
    v4l2 = cv2.videoio_registry.hasBackend(cv2.CAP_V4L2)
    out.append(
        Check("ok", "OpenCV V4L2", "backend available")
        if v4l2
        else Check(
            "fail",
            "OpenCV V4L2",
            "this OpenCV build has no V4L2 backend",
            "pip install opencv-python-headless (Linux wheels have it)",
        )
    )
    for mod, extra in (("depthai", "depthai"), ("hid", "hid")):
        if importlib.util.find_spec(mod) is None:
            out.append(
                Check(
                    "warn",
                    mod,
                    "not installed",
                    f"pip install 'watchpose[{extra}]' (needed for {'OAK cameras' if mod == 'depthai' else 'HID controllers'})",
                )
            )
        else:
            out.append(Check("ok", mod, "installed"))
    return out


def run(args: argparse.Namespace) -> int:
    host: PluginHost = getattr(args, "host", None) or PluginHost()
    if not args.listen > 0:
        raise ConfigError(f"--listen must be > 0 seconds, got {args.listen:g}")
    if not args.min_free_gb >= 0:
        raise ConfigError(f"--min-free-gb must be ≥ 0, got {args.min_free_gb:g}")
    for name in args.camera or []:
        host.registration("camera", name)  # an unknown name: one line listing the installed
    if args.motion_source:  # its name and options too, before any device is asked
        check_motion_source_options(host, args)
    checks = check_extras()
    checks += check_devices(host, args.camera)
    if args.motion_source:
        checks += check_listen(host, args)
    checks.append(check_disk(args.out, args.min_free_gb))
    checks += check_models(host, args.registry)
    for c in checks:
        print(c.line())
    failed = [c for c in checks if c.level == "fail"]
    print(f"{len(checks) - len(failed)} ok or warnings, {len(failed)} to fix")
    return 1 if failed else 0
