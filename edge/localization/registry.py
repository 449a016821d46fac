"""The model registry: one entry per object, keyed by the dataset's object id, found on one
search path.

An entry is a folder with a model card and the files it lists::

    REGISTRY/<object_id>/card.json    the model card (format watchpose-model-card/1)
    REGISTRY/<object_id>/model.onnx   the ONNX pose regressor the card names ("model")
    REGISTRY/<object_id>/map/…        the feature map the card names ("map"), if any

An entry has a regressor, a map, or both (``"model": null`` with a map: built by
``watchpose new-object --no-regressor``); every file of either is in the card's list.

**The search path** (:func:`registry_search_path`): the *user registry* first —
``$WATCHPOSE_HOME/models`` when ``WATCHPOSE_HOME`` is set, else
``$XDG_DATA_HOME/watchpose/models`` (by default ``~/.local/share/watchpose/models``),
where ``watchpose new-object`` registers what it makes — then the *shipped* registry
``models/registry/`` of the package, read-only. An object in both is the user's. Every
estimator, ``new-object`` and ``watchpose models`` use this path; ``--registry DIR``
replaces it with one folder.

**A card is verified when it loads** (:meth:`ModelCard.load`): each file of its
``files`` list (``{"path", "bytes", "sha256"}``, paths relative to the card's folder)
must be a regular file inside that folder — no absolute path, no ``..``, no symbolic
link — with that size and SHA-256; a card without a list (older ones) is checked the same
way for its ``model`` against ``model_sha256`` / ``model_bytes`` where it has them. A
card that fails is refused in one line (:class:`InputError`) naming the file.

A card also says which marker rigs mark the object (``rigs``: the estimator switches to
this entry when one of them is tracked), the pose frame (``frame``), optionally the
object calibration (``object_calibration``, as ``watchpose calibrate-object`` writes it)
and how the model was made and how well it does (``training``, ``evaluation``).
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Literal

from edge.errors import InputError

CARD_FORMAT = "watchpose-model-card/1"
CARD_NAME = "card.json"
HOME_ENV = "WATCHPOSE_HOME"

RegistryKind = Literal["user", "shipped", "given"]


def shipped_registry() -> Path:
    """The shipped registry ``models/registry`` (found without importing ``models``)."""
    spec = importlib.util.find_spec("models")
    if spec is None or not spec.submodule_search_locations:
        return Path("models") / "registry"
    return Path(next(iter(spec.submodule_search_locations))) / "registry"


def user_registry() -> Path:
    """Where the user's own entries go: ``$WATCHPOSE_HOME/models``, else
    ``$XDG_DATA_HOME/watchpose/models`` (default ``~/.local/share/watchpose/models``)."""
    home = os.environ.get(HOME_ENV)
    if home:
        return Path(home) / "models"
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "watchpose" / "models"


def registry_search_path(registry: str | Path | None = None) -> list[tuple[RegistryKind, Path]]:
    """The registries to search, first match wins: ``registry`` alone when given (the
    ``--registry`` flag), else the user registry then the shipped one."""
    if registry:
        return [("given", Path(registry))]
    return [("user", user_registry()), ("shipped", shipped_registry())]


def default_registry() -> Path:
    """The registry new entries are written to: the user registry."""
    return user_registry()


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def confined_file(folder: Path, rel: str, what: str) -> Path:
    """``folder/rel`` when ``rel`` is a relative path inside ``folder`` that names a
    regular file through no symbolic link; one :class:`InputError` naming ``what``
    otherwise."""
    pure = PurePosixPath(str(rel))
    if not str(rel) or pure.is_absolute() or ".." in pure.parts or "\\" in str(rel):
        raise InputError(f"{what}: file {rel!r} is not a path inside {folder}")
    path = folder
    for part in pure.parts:
        path = path / part
        try:
            st = path.lstat()
        except OSError:
            raise InputError(f"{what}: {rel} is missing") from None
        if stat.S_ISLNK(st.st_mode):
            raise InputError(f"{what}: {rel} is a symbolic link (refused: it may lead out)")
    if not stat.S_ISREG(path.lstat().st_mode):
        raise InputError(f"{what}: {rel} is not a regular file")
    return path


def card_files(folder: str | Path, paths: list[str]) -> list[dict[str, Any]]:
    """The ``files`` list of a card in ``folder`` for the files ``paths`` (relative,
    '/'-separated): what :meth:`ModelCard.load` checks."""
    root = Path(folder)
    out = []
    for rel in paths:
        p = confined_file(root, rel, f"registry entry {root}")
        out.append({"path": rel, "bytes": p.stat().st_size, "sha256": sha256_file(p)})
    return out


def _verify(folder: Path, entry: dict[str, Any], what: str) -> None:
    rel = entry.get("path")
    if not isinstance(rel, str):
        raise InputError(f"{what}: a files entry without a path: {entry!r}")
    p = confined_file(folder, rel, what)
    want_bytes, want_sha = entry.get("bytes"), entry.get("sha256")
    if want_bytes is not None and p.stat().st_size != want_bytes:
        raise InputError(
            f"{what}: {rel} has {p.stat().st_size} bytes, the card says {want_bytes} "
            "(truncated or replaced)"
        )
    if want_sha is not None and sha256_file(p) != want_sha:
        raise InputError(f"{what}: {rel} does not match its SHA-256 in the card (changed)")


@dataclass(frozen=True)
class ModelCard:
    """One registry entry (verified: see the module doc)."""

    object_id: str
    model_path: Path | None  # the regressor; None for an entry with a map only
    rigs: tuple[str, ...] = ()
    frame: str = "mcs"
    object_calibration: dict[str, Any] | None = None
    data: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None
    registry: RegistryKind = "given"

    @property
    def folder(self) -> Path:
        """The entry's folder (the card's)."""
        if self.path is not None:
            return self.path.parent
        assert self.model_path is not None, "a card without a path has a model"
        return self.model_path.parent

    def file(self, rel: str) -> Path:
        """A file of this entry that its card lists (checked when the card loaded)."""
        listed = {f.get("path") for f in self.data.get("files", ()) if isinstance(f, dict)}
        if rel not in listed and rel != self.data.get("model"):
            raise InputError(f"model card {self.path}: lists no file {rel!r}")
        return self.folder / rel

    @classmethod
    def load(cls, path: str | Path, registry: RegistryKind = "given") -> ModelCard:
        path = Path(path)
        what = f"model card {path}"
        try:
            d = json.loads(path.read_text())
        except OSError as exc:
            raise InputError(f"{what}: cannot read: {exc.strerror}") from exc
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"{what}: not valid JSON: {exc}") from exc
        if not isinstance(d, dict) or d.get("format") != CARD_FORMAT:
            got = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise InputError(f"{what}: format {got!r}; expected {CARD_FORMAT!r}")
        model = d.get("model")
        if "object_id" not in d or not (isinstance(model, str) or (model is None and d.get("map"))):
            raise InputError(f"{what}: needs object_id and model (or a map)")
        folder = path.parent
        files = d.get("files")
        if files is not None:
            if not isinstance(files, list):
                raise InputError(f"{what}: files must be a list, got {type(files).__name__}")
            for entry in files:
                if not isinstance(entry, dict):
                    raise InputError(f"{what}: a files entry must be an object: {entry!r}")
                _verify(folder, entry, what)
            if model is not None and model not in {f.get("path") for f in files}:
                raise InputError(f"{what}: its model {model!r} is not in its files list")
        elif model is None:
            raise InputError(f"{what}: an entry without a model needs a files list")
        else:  # an older card: its model, by model_sha256 / model_bytes where given
            _verify(
                folder,
                {
                    "path": d["model"],
                    "bytes": d.get("model_bytes"),
                    "sha256": d.get("model_sha256"),
                },
                what,
            )
        rigs = d.get("rigs", ())
        if not isinstance(rigs, list | tuple):
            raise InputError(f"{what}: rigs must be a list of rig names")
        calibration = d.get("object_calibration")
        return cls(
            object_id=str(d["object_id"]),
            model_path=None if model is None else folder / model,
            rigs=tuple(str(r) for r in rigs),
            frame=str(d.get("frame", "mcs")),
            object_calibration=calibration if isinstance(calibration, dict) else None,
            data=d,
            path=path,
            registry=registry,
        )


def scan_registry(registry: str | Path, kind: RegistryKind = "given") -> dict[str, ModelCard]:
    """Every card in ``registry`` by object id; :class:`InputError` for a missing folder,
    a card that fails its checks or two cards for one object."""
    root = Path(registry)
    if not root.is_dir():
        raise InputError(f"model registry {root}: no such folder")
    cards: dict[str, ModelCard] = {}
    for card_path in sorted(root.glob(f"*/{CARD_NAME}")):
        if card_path.parent.name.startswith("."):  # a registration under way (.tmp-NAME)
            continue
        card = ModelCard.load(card_path, kind)
        if card.object_id in cards:
            raise InputError(
                f"model registry {root}: two models for object {card.object_id!r} "
                f"({cards[card.object_id].path} and {card_path})"
            )
        cards[card.object_id] = card
    return cards


def find_cards(registry: str | Path | None = None) -> dict[str, ModelCard]:
    """Every entry on the search path by object id (the user's shadow the shipped ones);
    registries of the default path that do not exist (no user entry yet) are skipped, a
    ``registry`` given that does not exist is refused."""
    cards: dict[str, ModelCard] = {}
    for kind, root in reversed(registry_search_path(registry)):
        if kind != "given" and not root.is_dir():
            continue
        cards.update(scan_registry(root, kind))
    return cards


def find_entry(object_id: str, registry: str | Path | None = None) -> Path | None:
    """The folder of ``object_id`` on the search path, verified or not (for a refusal
    that names it), or None."""
    for _kind, root in registry_search_path(registry):
        if (root / object_id / CARD_NAME).exists() or (root / object_id).is_dir():
            return root / object_id
    return None
