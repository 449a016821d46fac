"""Marker rigs: the set of marker elements that share one marker coordinate system (MCS).

A rig file (JSON, units declared) lists elements in the spirit of ARToolKit's
multi-marker files::

    {
      "format": "watchpose-rig/1", "units": "metres", "name": "nestmarker-aruco",
      "elements": [
        {"name": "big", "family": "nested-aruco:DICT_4X4_50", "id": 7, "size_m": 0.100},
        {"name": "small", "family": "aruco:DICT_4X4_50", "id": 7, "size_m": 0.040,
         "parent": "big"},
        {"name": "extra", "family": "aruco:DICT_4X4_50", "id": 11, "size_m": 0.040,
         "position_m": [0.25, 0.0, 0.0], "rvec": [0, 0, 0]}
      ]
    }

``position_m`` and ``rvec`` (axis-angle, radians) give ``T_MCS←element``; both default to
zero (concentric with the MCS). ``"pose": "unknown"`` marks an element whose pose is to be
measured from frames where it is seen together with a known one. ``parent`` says the
element is printed inside another (nested); ``params`` carries family-specific settings
(ARToolKit pattern file and border ratio, AprilTag family options …).

Element corners in the element's own frame are ``(-s/2, s/2, 0), (s/2, s/2, 0),
(s/2, -s/2, 0), (-s/2, -s/2, 0)`` (TL, TR, BR, BL; x right, y up, z out of the face),
exactly the object points ``SOLVEPNP_IPPE_SQUARE`` requires.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, cast

import numpy as np

from edge import geometry
from edge.errors import ConfigError
from edge.files import read_json

RIG_FORMAT = "watchpose-rig/1"


def square_corners(size_m: float) -> np.ndarray:
    """Corners of a square of side ``size_m`` in its own frame (4×3, TL, TR, BR, BL)."""
    h = size_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


@dataclass(frozen=True)
class RigElement:
    """One printed marker square of a rig. ``size_m`` is the outer edge of its black square."""

    name: str
    family: str
    marker_id: int | str
    size_m: float
    R: np.ndarray = field(default_factory=lambda: np.eye(3))  # R_MCS←element
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))  # t_MCS←element, metres
    parent: str | None = None
    known: bool = True
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def family_name(self) -> str:
        """The family's plugin key, e.g. ``"aruco"`` for ``"aruco:DICT_4X4_50"``."""
        return self.family.split(":", 1)[0]

    @property
    def family_variant(self) -> str:
        """The part after the colon (dictionary, tag family …), or ``""``."""
        return self.family.split(":", 1)[1] if ":" in self.family else ""

    def corners_mcs(self) -> np.ndarray:
        """The element's four corners in the MCS (4×3, metres)."""
        return cast(
            "np.ndarray", square_corners(self.size_m) @ np.asarray(self.R).T + np.asarray(self.t)
        )

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "name": self.name,
            "family": self.family,
            "id": self.marker_id,
            "size_m": self.size_m,
        }
        if self.known:
            if np.any(np.asarray(self.t) != 0):
                d["position_m"] = np.asarray(self.t).tolist()
            rvec = geometry.axis_angle(self.R)
            if np.any(np.abs(rvec) > 0):
                d["rvec"] = rvec.tolist()
        else:
            d["pose"] = "unknown"
        if self.parent:
            d["parent"] = self.parent
        if self.params:
            d["params"] = self.params
        return d


_ELEMENT_KEYS = {"name", "family", "id", "size_m", "position_m", "rvec", "parent", "pose", "params"}


@dataclass(frozen=True)
class Rig:
    """A set of elements in one MCS. Element names are unique within a rig."""

    name: str
    elements: tuple[RigElement, ...]

    def __post_init__(self) -> None:
        names = [e.name for e in self.elements]
        if len(set(names)) != len(names):
            raise ConfigError(f"rig {self.name!r}: element names repeat: {names}")
        for e in self.elements:
            if e.parent is not None and e.parent not in names:
                raise ConfigError(
                    f"rig {self.name!r}: element {e.name!r} names parent {e.parent!r}, "
                    f"which is not in the rig (elements: {', '.join(names)})"
                )

    def element(self, name: str) -> RigElement:
        for e in self.elements:
            if e.name == name:
                return e
        raise KeyError(name)

    def find(self, family: str, marker_id: int | str) -> RigElement | None:
        """The element printed with this family and id, if the rig has one."""
        for e in self.elements:
            if e.family == family and e.marker_id == marker_id:
                return e
        return None

    @property
    def families(self) -> set[str]:
        return {e.family for e in self.elements}

    def with_element(self, element: RigElement) -> Rig:
        """A copy with ``element`` replacing the one of the same name."""
        return replace(
            self, elements=tuple(element if e.name == element.name else e for e in self.elements)
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": RIG_FORMAT,
            "units": "metres, radians (rvec: axis-angle of R_MCS<-element)",
            "name": self.name,
            "elements": [e.to_dict() for e in self.elements],
        }

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "rig") -> Rig:
        if not isinstance(data, dict) or "elements" not in data:
            raise ConfigError(f"{source}: a rig needs an 'elements' list")
        elements = []
        for i, raw in enumerate(data["elements"]):
            where = f"{source}: element {i}"
            if not isinstance(raw, dict):
                raise ConfigError(f"{where}: must be a table, got {type(raw).__name__}")
            unknown = set(raw) - _ELEMENT_KEYS
            if unknown:
                raise ConfigError(
                    f"{where}: unknown key {sorted(unknown)[0]!r}; valid keys: "
                    + ", ".join(sorted(_ELEMENT_KEYS))
                )
            for key in ("name", "family", "id", "size_m"):
                if key not in raw:
                    raise ConfigError(f"{where}: missing key {key!r}")
            size = raw["size_m"]
            if not isinstance(size, int | float) or size <= 0:
                raise ConfigError(f"{where}: size_m must be a positive number of metres")
            known = raw.get("pose", "known") != "unknown"
            t = np.asarray(raw.get("position_m", [0.0, 0.0, 0.0]), dtype=np.float64).reshape(3)
            R = geometry.rodrigues(np.asarray(raw.get("rvec", [0.0, 0.0, 0.0]), dtype=np.float64))
            elements.append(
                RigElement(
                    name=str(raw["name"]),
                    family=str(raw["family"]),
                    marker_id=raw["id"],
                    size_m=float(size),
                    R=R,
                    t=t,
                    parent=raw.get("parent"),
                    known=known,
                    params=dict(raw.get("params", {})),
                )
            )
        return cls(name=str(data.get("name", "rig")), elements=tuple(elements))

    @classmethod
    def load(cls, path: str | Path) -> Rig:
        data = read_json(path, "rig file")
        return cls.from_dict(data, source=f"rig file {path}")


def nestmarker(
    family_small: str,
    family_big: str,
    marker_id: int | str,
    *,
    inner_m: float = 0.040,
    outer_m: float = 0.100,
    name: str = "nestmarker",
    big_id: int | str | None = None,
    params_small: dict[str, Any] | None = None,
    params_big: dict[str, Any] | None = None,
) -> Rig:
    """The paper's Nestmarker as a rig: a ``inner_m`` marker nested (concentric, coplanar)
    inside an ``outer_m`` one. Defaults are the paper's 40 mm in 100 mm."""
    return Rig(
        name=name,
        elements=(
            RigElement(
                "big",
                family_big,
                marker_id if big_id is None else big_id,
                outer_m,
                params=params_big or {},
            ),
            RigElement(
                "small", family_small, marker_id, inner_m, parent="big", params=params_small or {}
            ),
        ),
    )
