"""Which registry entry's feature map the ``feature-map`` estimator localizes against.

A registry entry with a map has ``"map": "map"`` in its card (the map folder, relative to
the entry) and every file of that folder in the card's ``files`` list, so the card's own
check (size and SHA-256 of each file, confined to the entry) covers the map too
(:class:`edge.localization.ModelCard`).
"""

from __future__ import annotations

from pathlib import Path, PurePosixPath

from edge import ConfigError, InputError
from edge.localization import CARD_NAME, MAP_MANIFEST_NAME, ModelCard, find_cards


def has_map(card: ModelCard) -> bool:
    return isinstance(card.data.get("map"), str) and bool(card.data["map"])


def map_entry(model: str = "", registry: str = "") -> tuple[Path, ModelCard | None]:
    """The map folder and card of the entry ``model`` names: a card file, an entry
    folder, or an object id on the registry's search path (``registry``: one folder
    instead); empty: the only entry on the path that has a map. A map folder itself
    (``watchpose map``'s ``--out``) is taken as it is, without a card. One
    :class:`ConfigError` when there is none, or several to choose from."""
    if model and (Path(model) / MAP_MANIFEST_NAME).is_file():
        return Path(model), None
    try:
        card = _card(model, registry)
    except InputError as exc:
        raise ConfigError(str(exc)) from exc
    rel = card.data.get("map")
    if not has_map(card):
        raise ConfigError(
            f"model card {card.path}: the entry has no feature map (watchpose map DATASET "
            "--out ENTRY/map, or watchpose new-object builds one)"
        )
    pure = PurePosixPath(str(rel))
    if pure.is_absolute() or ".." in pure.parts:
        raise ConfigError(f"model card {card.path}: map {rel!r} is not a folder inside the entry")
    return card.folder / str(rel), card


def _card(model: str, registry: str) -> ModelCard:
    path = Path(model) if model else None
    if path is not None and path.suffix == ".json":
        return ModelCard.load(path)
    if path is not None and (path / CARD_NAME).is_file():
        return ModelCard.load(path / CARD_NAME)
    cards = find_cards(registry or None)
    mapped = sorted(oid for oid, c in cards.items() if has_map(c))
    if model:
        if model not in cards:
            raise ConfigError(
                f"estimator.feature-map.model {model!r}: not a card or entry folder, and no "
                f"such object in the registry; objects with a map: {', '.join(mapped) or '(none)'}"
            )
        return cards[model]
    if len(mapped) == 1:
        return cards[mapped[0]]
    if not mapped:
        raise ConfigError(
            "estimator feature-map: no registry entry has a feature map (give --model NAME "
            "of one that has, or estimator.feature-map.map=FOLDER)"
        )
    raise ConfigError(
        f"estimator feature-map: several objects have a map ({', '.join(mapped)}): give "
        "--model NAME"
    )
