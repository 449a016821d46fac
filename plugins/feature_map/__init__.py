"""The ``feature-map`` pose estimator: the camera pose to the millimetre by matching each
frame to the object's 3D feature map (``watchpose map``), tracked at camera rate.

Per frame (:meth:`FeatureMapEstimator.locate` → :class:`edge.localization.PoseEstimate`):

1. **track** — when the previous frame (index − 1, same size) was solved, its inlier
   2D–3D correspondences are followed by optical flow and the pose re-solved
   (``source: "track"``); every ``rematch_every`` frames, or when fewer than
   ``track_min_inliers`` survive, the frame is matched to the map instead;
2. **map** — a prior (the last good pose; else the regressor's pose when a
   ``prior_model`` is given; else none) picks the nearest mapping views, their points
   are matched to the frame's keypoints around their projections, then
   PnP-RANSAC + LM; without a prior (or when the guided pass fails) every map point is
   matched (``source: "map"``);
3. otherwise the regressor's pose, never confident (``"regressor"``), or nothing
   (``"none"``: a flat grey frame has no keypoints and gets no pose).

**Confident** only with ≥ ``min_inliers`` inliers, an inlier RMS reprojection error ≤
``max_rms_px`` (pixels of a 1280-wide frame, scaled with the width), inliers spread over
the image (their standard deviation ≥ ``min_spread`` of the width), a camera centre
the inliers' geometry determines to ``max_position_std_m`` (metres at any frame size: a
smaller frame's poses are less precise and less often confident; predicted from the PnP
Jacobian at the inliers' RMS: near-collinear inliers on a repeated stripe fail it), at
least ``min_inlier_ratio`` of the final pass's matches as inliers (a pose 236 mm off on a
brick wall had 45 %, the correct ones of the same run ≥ 58 %), a camera centre that
moves by ≤ ``max_halves_m`` (metres likewise) when the pose is refined on any half
of the inliers alone (left, right, top, bottom: a wrong pose that a patch of the map
agrees with moves; :meth:`~plugins.feature_map.localizer.Solution.halves_disagreement_m`)
and, where a regressor's prior exists, within ``prior_max_m`` / ``prior_max_deg`` of it.

The frame's own intrinsics are used (a 1280×720 camera on a map built at 1024×768
works: the keypoints are matched in the frame's own pixels).

Options (``[estimator.feature-map]``): ``model`` — the registry entry whose map to use (an
object id on the registry's search path, a card or an entry folder; empty: the only
entry with a map), its regressor the prior (``registry``: one registry folder instead of
the search path); ``map`` — a map folder instead of an entry; ``threads`` — OpenCV's
threads (``cv2.setNumThreads``: process-wide; default 1); ``features`` — keypoints per
frame (default 3000, as many as a mapping view has: 2000 gave 153 instead of 164
confident of 200 held-out views, 46.5 instead of 57 % re-lit, in 1/1.19 of the time);
``views`` — nearest mapping views whose points are candidates (6); ``radius_px`` —
guided search radius (40); ``min_inliers`` (20); ``max_rms_px`` (2.5); ``min_spread``
(0.05); ``track`` — follow frames by optical flow (true); ``track_min_inliers`` (30);
``rematch_every`` (15 frames); ``prior_model`` — an ONNX regressor (``onnx``
estimator's ``model`` option) for the coarse prior (empty: none); ``prior_max_m`` (0.3)
and ``prior_max_deg`` (20); ``max_position_std_m`` (0.003); ``object_id`` — the object
the session is about (empty: the map's; another is one ConfigError); ``min_inlier_ratio``
(0.5); ``max_halves_m`` (0.03).
"""

from __future__ import annotations

import logging
from typing import Any

import cv2
import numpy as np

from edge import (
    CameraPose,
    ConfigError,
    Frame,
    InputError,
    Intrinsics,
    ObjectInfo,
    PoseEstimator,
    Registration,
    hookimpl,
)
from edge.geometry import rotation_error_deg
from edge.localization import (
    FeatureMap,
    ModelCard,
    PoseEstimate,
    detect_features,
    load_map,
    make_detector,
)

log = logging.getLogger("watchpose.feature_map")

# the last confident pose is the next frame's prior for this many frames (at 30 fps 1 s);
# an older one, or one from a frame that does not come before (a still of `eval`, a
# replay restarted), is no prior
PRIOR_MAX_GAP = 30


class FeatureMapEstimator:
    """``PoseEstimator`` over one object's feature map (see the module doc)."""

    def __init__(
        self,
        ctx: Any,
        map: str = "",
        threads: int = 1,
        features: int = 3000,
        views: int = 6,
        radius_px: float = 40.0,
        min_inliers: int = 20,
        max_rms_px: float = 2.5,
        min_spread: float = 0.05,
        track: bool = True,
        track_min_inliers: int = 30,
        rematch_every: int = 15,
        prior_model: str = "",
        prior_max_m: float = 0.3,
        prior_max_deg: float = 20.0,
        max_position_std_m: float = 0.003,
        object_id: str = "",
        min_inlier_ratio: float = 0.5,
        max_halves_m: float = 0.03,
        model: str = "",
        registry: str = "",
    ) -> None:
        from dataclasses import replace

        from plugins.feature_map.entry import map_entry
        from plugins.feature_map.localizer import MapMatcher

        self.card: ModelCard | None = None
        if not map:  # a registry entry's map, and its regressor as the prior
            map_dir, self.card = map_entry(model or object_id, registry)
            map = str(map_dir)
            if not prior_model and self.card is not None and self.card.data.get("model"):
                prior_model = str(self.card.path)
        if threads < 1 or features < 50 or min_inliers < 6 or views < 1:
            raise ConfigError(
                "estimator.feature-map: threads ≥ 1, features ≥ 50, min_inliers ≥ 6, views ≥ 1"
            )
        try:
            self.map: FeatureMap = load_map(map)
        except InputError as exc:
            raise ConfigError(str(exc)) from exc
        if object_id and object_id != self.map.object_id:
            raise ConfigError(
                f"map {self.map.root}: is of object {self.map.object_id!r}, not {object_id!r}"
            )
        cv2.setNumThreads(int(threads))
        self.detector = make_detector(replace(self.map.feature, max_features=int(features)))
        self.matcher = MapMatcher(self.map, views=views, radius_px=radius_px)
        self.min_inliers = int(min_inliers)
        self.max_rms_px = float(max_rms_px)
        self.min_spread = float(min_spread)
        self.track_enabled = bool(track)
        self.track_min_inliers = int(track_min_inliers)
        self.rematch_every = int(rematch_every)
        self.prior_max_m = float(prior_max_m)
        self.prior_max_deg = float(prior_max_deg)
        self.max_position_std_m = float(max_position_std_m)
        self.min_inlier_ratio = float(min_inlier_ratio)
        self.max_halves_m = float(max_halves_m)
        self.current = self.map.object_id
        self.regressor: PoseEstimator | None = None
        if prior_model:
            self.regressor = ctx.host.create("estimator", "onnx", ctx, {"model": prior_model})
            rframe = self.regressor.object_info(self.regressor.select_for_rig(None)).frame
            if rframe != self.map.frame:
                raise ConfigError(
                    f"estimator.feature-map.prior_model predicts in the {rframe!r} frame, the "
                    f"map {map} is in the {self.map.frame!r} frame"
                )
        self._state: Any = None
        self._since_match = 0
        self.last: PoseEstimate = PoseEstimate.none()
        self._good: CameraPose | None = None  # the last confident pose: the next prior
        self._good_index = -1  # … of this frame

    # -- the PoseEstimator surface ---------------------------------------------------

    def objects(self) -> list[str]:
        """One map, one object."""
        return [self.map.object_id]

    def object_info(self, object_id: str) -> ObjectInfo:
        """The map's frame; the rigs, object calibration and rig of the registry entry's
        card, else those its dataset had (the map manifest's ``rigs``,
        ``object_calibration``, ``rig``)."""
        self._check_object(object_id)
        card = self.card
        if card is not None:
            rig = card.data.get("rig")
            return ObjectInfo(
                object_id=self.map.object_id,
                frame=self.map.frame,
                rigs=card.rigs,
                object_calibration=card.object_calibration,
                rig=rig if isinstance(rig, dict) else None,
                source=str(card.path),
            )
        m = self.map.manifest
        return ObjectInfo(
            object_id=self.map.object_id,
            frame=self.map.frame,
            rigs=tuple(str(r) for r in m.get("rigs", ())),
            object_calibration=m.get("object_calibration"),
            rig=m.get("rig"),
            source=f"map {self.map.root}",
        )

    def select_for_rig(self, rig_name: str | None) -> str:
        """One map, one object: always the map's object id."""
        return self.current

    def estimate(self, frame: Frame, object_id: str) -> PoseEstimate:
        """Track, match or fall back (:meth:`locate`), in the map's frame."""
        self._check_object(object_id)
        return self.locate(frame)

    def reset(self) -> None:
        """Forget the last pose and the tracked points (the next frame is not the
        continuation of the last, e.g. unrelated still images)."""
        self._state = None
        self._since_match = 0
        self.last = PoseEstimate.none()
        self._good = None

    def close(self) -> None:
        if self.regressor is not None:
            self.regressor.close()

    def _check_object(self, object_id: str | None) -> None:
        if object_id is not None and object_id != self.map.object_id:
            raise InputError(
                f"map {self.map.root}: is for object {self.map.object_id!r}, not {object_id!r}"
            )

    # -- per frame ---------------------------------------------------------------------

    def locate(self, frame: Frame) -> PoseEstimate:
        """Track, match or fall back (see the module doc) and say how sure."""
        from plugins.feature_map.tracking import track

        intr = frame.intrinsics
        if intr is None:
            raise InputError(f"frame {frame.index} from {frame.source}: no intrinsics")
        if intr.size != (frame.image.shape[1], frame.image.shape[0]):
            intr = intr.scaled(frame.image.shape[1], frame.image.shape[0])
        gray = frame.gray
        scale = intr.width / 1280.0
        if self._good is not None and not 0 < frame.index - self._good_index <= PRIOR_MAX_GAP:
            self._good = None  # a still, a jump or a restart: that pose says nothing here
        st = self._state
        continuing = (
            st is not None
            and self.track_enabled
            and frame.index == st.index + 1
            and st.size == intr.size
            and self._since_match < self.rematch_every
        )
        if continuing:
            sol = track(st, gray, self.map.points, intr, 3.0 * max(scale, 0.5))
            if sol is not None and sol.inliers >= self.track_min_inliers:
                tracked = self._judge(sol, intr, "track", None)
                if tracked.confident:
                    self._remember(gray, sol, frame.index, intr)
                    self._since_match += 1
                    self._good_index = frame.index
                    return tracked
        prior = self._good
        regressor_pose = None
        if prior is None and self.regressor is not None:
            regressor_pose = self._regress(frame)
            prior = regressor_pose
        xy, desc, kp_scale = detect_features(self.detector, gray)
        sol = self.matcher.locate(xy, desc, intr, prior, kp_scale) if len(xy) >= 6 else None
        est: PoseEstimate | None = (
            self._judge(sol, intr, "map", regressor_pose) if sol is not None else None
        )
        if (est is None or not est.confident) and regressor_pose is not None and len(xy) >= 6:
            # a regressor's prior that is off leads the guided search to the wrong mapping
            # views (new-object's entry, its regressor ~150 mm / 8° off: 89 of its 200
            # held-out views confident with the prior alone, 146 without it, 142 with this
            # retry): search the whole map too. (The last confident pose as the prior is
            # not retried: a few lost frames after it, guided matching is what finds the
            # object again, and a lost camera would pay two searches a frame.)
            unguided = self.matcher.locate(xy, desc, intr, None, kp_scale)
            again = self._judge(unguided, intr, "map", regressor_pose) if unguided else None
            if again is not None and (again.confident or est is None):
                sol, est = unguided, again
        if est is not None and est.confident:
            assert sol is not None
            self._remember(gray, sol, frame.index, intr)
            self._since_match = 0
            self._good_index = frame.index
            return est
        # matching failed or is not sure: the regressor's pose, flagged as coarse, where
        # there is one (an unconfident map pose can be far off: the shipped entry's
        # held-out views, 304 mm mean, against the regressor's 36 mm), else the map's say
        self._state = None
        if self.regressor is not None:
            pose = regressor_pose if regressor_pose is not None else self._regress(frame)
            est = PoseEstimate(pose, "regressor") if pose is not None else est
        self.last = est if est is not None else PoseEstimate.none()
        return self.last

    def _regress(self, frame: Frame) -> CameraPose | None:
        """The regressor's pose of ``frame`` (the map's frame, checked when it loaded)."""
        assert self.regressor is not None
        return self.regressor.estimate(frame, self.regressor.select_for_rig(None)).pose

    def _remember(self, gray: np.ndarray, sol: Any, index: int, intr: Intrinsics) -> None:
        """Keep a confident solution's inliers to track into the next frame."""
        from plugins.feature_map.tracking import TrackState

        self._state = TrackState(gray, sol.xy, sol.point_ids, sol.rvec, sol.tvec, index, intr.size)

    def _judge(
        self, sol: Any, intr: Intrinsics, source: str, prior: CameraPose | None
    ) -> PoseEstimate:
        pose = sol.pose()
        scale = max(intr.width / 1280.0, 1.0)  # coarse pyramid levels: ≥ 1 px at any size
        spread = float(np.sqrt(np.mean(np.var(sol.xy, axis=0)))) / intr.width
        confident = (
            sol.inliers >= self.min_inliers
            and sol.rms_px <= self.max_rms_px * scale
            and spread >= self.min_spread
            and sol.inliers >= self.min_inlier_ratio * sol.matches
            # in metres whatever the frame's size: a smaller frame's pose is less
            # precise and is confident less often (a 640×480 view of one flat patch, σ
            # 5.8 mm, was 74 mm off)
            and sol.position_std_m(self.map.points, intr) <= self.max_position_std_m
            and sol.halves_disagreement_m(self.map.points, intr) <= self.max_halves_m
        )
        if confident and prior is not None:
            far = float(np.linalg.norm(pose.position - prior.position)) > self.prior_max_m
            turned = rotation_error_deg(pose.quaternion, prior.quaternion) > self.prior_max_deg
            confident = not (far or turned)
        est = PoseEstimate(
            pose=pose,
            source=source,
            inliers=sol.inliers,
            reprojection_error_px=sol.rms_px,
            confident=bool(confident),
        )
        self.last = est
        if est.confident:
            self._good = pose
        return est


@hookimpl
def watchpose_register_estimators() -> list[Registration]:
    return [
        Registration(
            "feature-map",
            FeatureMapEstimator,
            "camera pose to the millimetre: frames matched to the object's 3D feature map "
            "(OpenCV ORB, PnP-RANSAC), tracked by optical flow",
        )
    ]
