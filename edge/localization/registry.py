"""The model registry: one model per object, keyed by the dataset's object id.

A registry is a folder with one sub-folder per object::

    REGISTRY/<object_id>/card.json    the model card (format watchpose-model-card/1)
    REGISTRY/<object_id>/model.onnx   the ONNX model the card names (its "model" key)

The ``onnx`` estimator plugin reads it; ``models/`` writes it. A card says which object the model is for (``object_id``, equal to the ONNX metadata's
``watchpose.object``), which marker rigs mark that object (``rigs``: rig names; the
estimator switches to this model when one of them is tracked), the pose frame
(``frame``), optionally the object calibration (``object_calibration``, as written by
``watchpose calibrate-object``), and how the model was made and how well it does
(``training``, ``evaluation``). The shipped registry is ``models/registry/`` of this
repository.
"""

from __future__ import annotations

import importlib.util
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from edge.errors import InputError

CARD_FORMAT = "watchpose-model-card/1"
CARD_NAME = "card.json"


def default_registry() -> Path:
    """The shipped registry ``models/registry`` (found without importing ``models``)."""
    spec = importlib.util.find_spec("models")
    if spec is None or not spec.submodule_search_locations:
        return Path("models") / "registry"
    return Path(next(iter(spec.submodule_search_locations))) / "registry"


@dataclass(frozen=True)
class ModelCard:
    """One registry entry."""

    object_id: str
    model_path: Path
    rigs: tuple[str, ...] = ()
    frame: str = "mcs"
    object_calibration: dict[str, Any] | None = None
    data: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    @classmethod
    def load(cls, path: str | Path) -> ModelCard:
        path = Path(path)
        try:
            d = json.loads(path.read_text())
        except OSError as exc:
            raise InputError(f"model card {path}: cannot read: {exc.strerror}") from exc
        except json.JSONDecodeError as exc:
            raise InputError(f"model card {path}: not valid JSON: {exc}") from exc
        if not isinstance(d, dict) or d.get("format") != CARD_FORMAT:
            got = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise InputError(f"model card {path}: format {got!r}; expected {CARD_FORMAT!r}")
        try:
            return cls(
                object_id=str(d["object_id"]),
                model_path=(path.parent / str(d["model"])).resolve(),
                rigs=tuple(str(r) for r in d.get("rigs", ())),
                frame=str(d.get("frame", "mcs")),
                object_calibration=d.get("object_calibration"),
                data=d,
                path=path,
            )
        except (KeyError, TypeError) as exc:
            raise InputError(f"model card {path}: needs object_id and model: {exc}") from exc


def scan_registry(registry: str | Path) -> dict[str, ModelCard]:
    """Every card in ``registry`` by object id; :class:`InputError` for a missing folder,
    an unreadable card or two cards for one object."""
    root = Path(registry)
    if not root.is_dir():
        raise InputError(f"model registry {root}: no such folder")
    cards: dict[str, ModelCard] = {}
    for card_path in sorted(root.glob(f"*/{CARD_NAME}")):
        card = ModelCard.load(card_path)
        if card.object_id in cards:
            raise InputError(
                f"model registry {root}: two models for object {card.object_id!r} "
                f"({cards[card.object_id].path} and {card_path})"
            )
        cards[card.object_id] = card
    return cards
