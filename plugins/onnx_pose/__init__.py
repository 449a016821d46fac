"""The ``onnx`` pose estimator: camera pose from the image alone, with onnxruntime on the CPU.

One model per object (:mod:`edge.localization.registry`): the estimator reads a registry
of model cards + ONNX files keyed by the dataset's object id and switches live to the
model of the object whose marker rig is in view (:meth:`OnnxPoseEstimator.select_for_rig`).
Any file that meets the contract of ``docs/conventions.md`` ("ONNX pose models") loads; one
that does not is refused in one line naming what was expected.

Options (``[estimator.onnx]``): ``model`` — an ``.onnx`` file, a model card, a registry
folder, or an object id of the registry (empty: every model of the registry);
``registry`` — one registry folder instead of the search path (default: the user
registry, then the shipped ``models/registry``: :func:`edge.localization.registry_search_path`);
``threads`` — onnxruntime's intra-op threads (default 1: one core); ``object_id`` — the
object to start with (default: the only or first one).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

from edge import ConfigError, Frame, InputError, ObjectInfo, PoseEstimate, Registration, hookimpl

if TYPE_CHECKING:
    from plugins.onnx_pose.model import OnnxPoseModel

log = logging.getLogger("watchpose.onnx_pose")


class OnnxPoseEstimator:
    """``PoseEstimator`` over a registry of per-object ONNX models (loaded lazily)."""

    def __init__(
        self,
        ctx: Any,
        model: str = "",
        registry: str = "",
        threads: int = 1,
        object_id: str = "",
    ) -> None:
        from edge.localization import CARD_NAME, ModelCard, find_cards, scan_registry
        from plugins.onnx_pose.model import OnnxPoseModel

        if threads < 1:
            raise ConfigError(f"estimator.onnx.threads must be ≥ 1, got {threads}")
        self.threads = int(threads)
        self._models: dict[str, OnnxPoseModel] = {}
        self.cards: dict[str, ModelCard] = {}
        target = Path(model) if model else None
        try:
            if target is not None and target.suffix == ".onnx":
                m = OnnxPoseModel(target, threads)
                self._models[m.object_id] = m
                card_path = target.parent / CARD_NAME
                if card_path.is_file():
                    card = ModelCard.load(card_path)
                    if card.object_id == m.object_id:
                        self.cards[card.object_id] = card
            elif target is not None and target.suffix == ".json":
                card = ModelCard.load(target)
                self.cards[card.object_id] = card
            elif target is not None and target.is_dir():
                single = target / CARD_NAME
                if single.is_file():
                    card = ModelCard.load(single)
                    self.cards = {card.object_id: card}
                else:
                    self.cards = scan_registry(target)
            else:
                found = find_cards(registry or None)
                if model:
                    if model not in found:
                        raise ConfigError(
                            f"estimator.onnx.model {model!r}: not a file and no such object in "
                            f"the registry; objects: {', '.join(sorted(found)) or '(none)'}"
                        )
                    found = {model: found[model]}
                self.cards = found
        except InputError as exc:
            raise ConfigError(str(exc)) from exc
        # an entry with a map and no regressor is the feature-map estimator's alone
        self.cards = {oid: c for oid, c in self.cards.items() if c.model_path is not None}
        objects = sorted(set(self._models) | set(self.cards))
        if not objects:
            raise ConfigError("estimator onnx: no pose model found (give --model FILE)")
        if object_id and object_id not in objects:
            raise ConfigError(
                f"estimator.onnx.object_id {object_id!r} has no model; objects: "
                + ", ".join(objects)
            )
        self._objects = objects
        self.current = object_id or objects[0]
        self._rig_to_object = {r: oid for oid, c in self.cards.items() for r in c.rigs}
        self.model(self.current)  # load (and check) the first model now, not on frame 1

    def model(self, object_id: str | None = None) -> OnnxPoseModel:
        """The :class:`~plugins.onnx_pose.model.OnnxPoseModel` of ``object_id`` (default:
        the current object), loaded on first use."""
        from plugins.onnx_pose.model import OnnxPoseModel

        oid = object_id or self.current
        m = self._models.get(oid)
        if m is None:
            card = self.cards.get(oid)
            if card is None:
                raise ConfigError(f"no pose model for object {oid!r}; objects: {self._objects}")
            try:
                assert card.model_path is not None  # cards without a model were left out
                m = OnnxPoseModel(card.model_path, self.threads)
            except InputError as exc:
                raise ConfigError(str(exc)) from exc
            if m.object_id != oid:
                raise ConfigError(
                    f"model card {card.path}: is for object {oid!r} but its model "
                    f"{card.model_path.name} says {m.object_id!r}"
                )
            self._models[oid] = m
        return m

    # -- the PoseEstimator protocol ------------------------------------------------------

    def objects(self) -> list[str]:
        return list(self._objects)

    def object_info(self, object_id: str) -> ObjectInfo:
        """From the object's card (rigs, calibration, rig); the frame from its model."""
        card = self.cards.get(object_id)
        frame = self.model(object_id).frame
        if card is None:
            return ObjectInfo(
                object_id=object_id, frame=frame, source=str(self.model(object_id).path)
            )
        rig = card.data.get("rig")
        return ObjectInfo(
            object_id=object_id,
            frame=frame,
            rigs=card.rigs,
            object_calibration=card.object_calibration,
            rig=rig if isinstance(rig, dict) else None,
            source=str(card.path),
        )

    def select_for_rig(self, rig_name: str | None) -> str:
        """Switch to the model of the object marked by rig ``rig_name`` (if a card names
        it); returns the current object id."""
        if rig_name is not None:
            oid = self._rig_to_object.get(rig_name)
            if oid is not None and oid != self.current:
                log.info("pose model: rig %r in view, switching to object %r", rig_name, oid)
                self.current = oid
        return self.current

    def estimate(self, frame: Frame, object_id: str | None = None) -> PoseEstimate:
        """The regressed camera pose (metres, the model's frame) of ``frame``: coarse, and
        never ``confident`` (a regressor cannot check its own answer)."""
        pose = self.model(object_id).estimate(frame.image, frame.intrinsics)
        return PoseEstimate(pose=pose, source="regressor")

    def close(self) -> None:
        self._models.clear()


@hookimpl
def watchpose_register_estimators() -> list[Registration]:
    return [
        Registration(
            "onnx",
            OnnxPoseEstimator,
            "camera pose from the image alone: per-object ONNX models (onnxruntime, CPU)",
        )
    ]
