"""The layout is a contract: who may import what (the public plugin API and the wings).

* ``plugins/``, ``examples/`` and ``firmware_bridge/`` import only the public API: the
  top-level ``edge`` (names in ``edge.__all__``), ``edge.geometry``, ``edge.markers`` and
  ``edge.dataset`` (names in their ``__all__``).
* ``models/`` (training, export, the shipped model's build) stands above the plugins: it
  imports the public API, the plugins (the simulator renders its training views), the
  plugin host (``edge.host.registry.PluginHost``, to run them) and the core's file helpers
  (``edge.files``: atomic writes); nothing in ``edge/``,
  ``plugins/`` or ``firmware_bridge/`` imports it — the host reaches it only through the
  ``train`` command it registers (``watchpose_register_commands``).
* Inside ``edge/``, each wing imports only the wings below it in the pipeline; imports under
  ``if TYPE_CHECKING:`` are annotations, not dependencies, and are not counted.
* Nothing in ``edge/`` imports ``firmware_bridge``, a plugin or ``models``.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORE = {
    "edge",
    "edge.types",
    "edge.rig",
    "edge.errors",
    "edge.geometry",
    "edge.files",
    "edge.camera_store",
}
PUBLIC_PACKAGES = {"edge", "edge.geometry", "edge.markers", "edge.dataset", "edge.localization"}
# wing -> the wings it may import (besides the core and itself)
WING_DEPENDS = {
    "host": set(),
    "markers": set(),
    "dataset": {"markers"},
    "collection": {"host", "markers", "dataset"},
    "postprocess": {"markers", "dataset"},
    "localization": {"host", "markers", "dataset", "collection"},
    "pipeline": {"host", "markers", "dataset", "collection", "localization"},
    "cli": {"host", "markers", "dataset", "collection", "postprocess", "localization", "pipeline"},
}


def python_files(folder: str) -> list[Path]:
    return sorted(p for p in (ROOT / folder).rglob("*.py") if "build" not in p.parts)


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


def runtime_imports(path: Path) -> list[tuple[int, str, list[str]]]:
    """``(line, module, names)`` of every import outside ``if TYPE_CHECKING:`` blocks;
    ``names`` is empty for ``import module``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out: list[tuple[int, str, list[str]]] = []

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                for sub in child.orelse:
                    visit(sub)
                continue
            if isinstance(child, ast.Import):
                out.extend((child.lineno, a.name, []) for a in child.names)
            elif isinstance(child, ast.ImportFrom) and child.module and child.level == 0:
                out.append((child.lineno, child.module, [a.name for a in child.names]))
            visit(child)

    visit(tree)
    return out


# what models/ may import besides the public API: the host that runs the simulator plugins,
# the core's file helpers (atomic writes) and its errors (all public through edge too);
# None: any name of the module
MODELS_ALSO: dict[str, set[str] | None] = {
    "edge.host.registry": {"PluginHost"},
    "edge.files": None,
    "edge.errors": None,
}


def public_api_violations(path: Path, also: dict[str, set[str] | None] | None = None) -> list[str]:
    bad = []
    for line, module, names in runtime_imports(path):
        if module != "edge" and not module.startswith("edge."):
            continue
        where = f"{path.relative_to(ROOT)}:{line}"
        if also and module in also:
            open_names = also[module]
            if open_names is not None:
                bad += [f"{where}: {module}.{n} is not open to it" for n in names
                        if n not in open_names]  # fmt: skip
            continue
        if module not in PUBLIC_PACKAGES:
            bad.append(f"{where}: imports internal module {module}")
            continue
        exported = set(getattr(importlib.import_module(module), "__all__", []))
        if module == "edge":
            exported |= {"geometry", "markers", "dataset", "localization"}
        for name in names:
            if module != "edge.geometry" and name not in exported:
                bad.append(f"{where}: {module}.{name} is not in the public API")
    return bad


@pytest.mark.parametrize("folder", ["plugins", "examples", "firmware_bridge"])
def test_outside_edge_only_the_public_api_is_imported(folder: str) -> None:
    bad = [v for p in python_files(folder) for v in public_api_violations(p)]
    assert not bad, "\n".join(bad)


def test_models_import_the_public_api_and_the_plugin_host_only() -> None:
    bad = [v for p in python_files("models") for v in public_api_violations(p, MODELS_ALSO)]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("folder", ["edge", "plugins", "firmware_bridge"])
def test_nothing_below_models_imports_it(folder: str) -> None:
    """The host reaches ``models/`` only through the ``train`` command it registers."""
    bad = []
    for path in python_files(folder):
        rel = str(path.relative_to(ROOT))
        for node in ast.walk(ast.parse(path.read_text())):
            mods = []
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                mods = [node.module]
            if any(m.split(".")[0] == "models" for m in mods):
                bad.append(f"{rel}:{node.lineno} imports models")
    assert not bad, "\n".join(bad)


def test_the_contract_checker_catches_an_internal_import(tmp_path: Path) -> None:
    sneaky = ROOT / "plugins" / "_contract_probe.py"
    sneaky.write_text(
        "from edge.host.loop import Session\nfrom edge import Frame\n"
        "if True:\n    from edge.markers import _private\n"
    )
    try:
        bad = public_api_violations(sneaky)
    finally:
        sneaky.unlink()
    assert any("internal module edge.host.loop" in b for b in bad)
    assert any("edge.markers._private" in b for b in bad)
    assert not any("edge.Frame" in b for b in bad)


def _wing_of(module: str) -> str | None:
    if module in CORE:
        return None
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "edge" else None


@pytest.mark.parametrize("wing", sorted(WING_DEPENDS))
def test_each_wing_imports_only_the_wings_below_it(wing: str) -> None:
    allowed = WING_DEPENDS[wing] | {wing}
    bad = []
    for path in python_files(f"edge/{wing}"):
        for line, module, names in runtime_imports(path):
            where = f"{path.relative_to(ROOT)}:{line}"
            top = module.split(".")[0]
            if top in ("plugins", "firmware_bridge"):
                bad.append(f"{where}: edge/{wing} imports {module}")
                continue
            if top != "edge":
                continue
            if module == "edge":  # only the core modules, never the public re-exports
                extra = [n for n in names if f"edge.{n}" not in CORE and n != "__version__"]
                if extra:
                    bad.append(f"{where}: 'from edge import {', '.join(extra)}' (use the module)")
                continue
            other = _wing_of(module)
            if other is not None and other not in allowed:
                bad.append(f"{where}: edge/{wing} imports {module}")
    assert not bad, "\n".join(bad)


def test_core_modules_import_no_wing() -> None:
    bad = []
    for name in ("types", "rig", "errors", "geometry", "files"):
        path = ROOT / "edge" / f"{name}.py"
        for line, module, _ in runtime_imports(path):
            if module.startswith("edge.") and module not in CORE:
                bad.append(f"edge/{name}.py:{line}: imports {module}")
    assert not bad, "\n".join(bad)


def test_edge_names_no_plugin_and_no_firmware_bridge() -> None:
    """Not even in annotations or function bodies (the issue's ``grep -rn firmware_bridge
    edge/`` finds nothing)."""
    bad = []
    for path in python_files("edge"):
        text = path.read_text()
        if "firmware_bridge" in text:
            bad.append(f"{path.relative_to(ROOT)} names firmware_bridge")
        for node in ast.walk(ast.parse(text)):
            mods = []
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                mods = [node.module]
            bad += [
                f"{path.relative_to(ROOT)}:{node.lineno} imports {m}"
                for m in mods
                if m.split(".")[0] in ("plugins", "firmware_bridge")
            ]
    assert not bad, "\n".join(bad)


def test_public_names_resolve() -> None:
    for package in PUBLIC_PACKAGES - {"edge.geometry"}:
        mod = importlib.import_module(package)
        missing = [n for n in mod.__all__ if not hasattr(mod, n)]
        assert not missing, f"{package}.__all__ lists {missing}"
