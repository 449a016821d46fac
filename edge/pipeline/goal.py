"""The collection stage's companion sink ``new-object-goal``: it ends the session once the
coverage goal is met, and records how exact each kept sample's label is where the camera
knows the truth (the simulator).

* **Goal.** The sink keeps its own copy of the session's virtual balls (the ``[collect]``
  settings, centred as the processor centres them: on the object calibration's ball
  centre), re-seeded from the dataset on ``--resume`` and fed every kept sample. It asks
  the session to stop through its command channel (``stop``; the frames already queued
  are still processed) when every shell's coverage reaches ``collect.goal_coverage``;
  when the hint has had nothing left to point at for :data:`NOTHING_LEFT_FRAMES` frames
  with a located camera (the processor hints until the hinted ball is full, so this means
  every target it could still send the operator to is covered); or when ``stall_frames``
  frames in a row (0 = never) brought no new kept sample (the operator is being sent to
  targets nobody can reach: behind a wall, where the marker is hidden) *and* no other shell
  is left below the goal. While one is, a stall first gives up the hinted shell instead
  (``skip_shell``: the hint goes on to the nearest shell below the goal) and the count
  starts again — without it a session could end with a shell never entered. A shell
  given up counts as done for the goal: once every other shell reaches it, the session
  ends (else it would run to its frame limit on the last shell's slow trickle).
* **Label accuracy.** For each kept sample whose frame carries the simulator's truth
  (``frame.truth["rigs"][rig]["camera_pose_mcs"]``), the truth in the sample's frame (the
  object frame through the session's object calibration, as the processor maps the
  tracked pose) against the stored pose: one JSON line per sample in ``truth_file``
  (``frame_index``, ``shell_m``, ``position_error_mm``, ``rotation_error_deg``).
* **Frames.** ``frames_file`` counts the collection's frames over every attempt (a
  ``--resume`` adds to it), written every :data:`FRAMES_EVERY` frames and at the end, so
  that ``--max-collect-frames`` bounds the whole collection (a ``kill -9`` loses at most
  that many frames of the count).

Registered in-process by ``watchpose new-object`` (:func:`register`), not through an
entry point: it is part of that command, not a plugin a user picks.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path
from typing import Any

import numpy as np

from edge import geometry
from edge.collection.object_calibration import ObjectCalibration
from edge.collection.processor import CollectConfig
from edge.files import write_json_atomic
from edge.host import config as config_mod
from edge.host.control import Command
from edge.host.hookspecs import PluginContext, Registration, hookimpl
from edge.host.registry import PluginHost
from edge.host.session_info import FrameResult, SessionInfo, SessionSummary
from edge.types import CameraPose, Frame, Sample

log = logging.getLogger("watchpose.new_object")

SINK_NAME = "new-object-goal"
# tracked frames in a row with no hint (nothing left to cover) that end the session
NOTHING_LEFT_FRAMES = 30
# the frame count is written this often (a small atomic write: ~0.1 ms every 1 s at 10 fps)
FRAMES_EVERY = 10


def frames_counted(path: str | Path) -> int:
    """The frames ``frames_file`` counted so far (0 when there is none yet)."""
    try:
        return int(json.loads(Path(path).read_text())["frames"])
    except (OSError, ValueError, KeyError, TypeError):
        return 0


class GoalSink:
    """See the module doc. ``truth_file``: where the label errors go ('' = nowhere);
    ``stall_frames``: processed frames without a new sample that end the session."""

    wants_frames = True
    wants_overlay = False
    drop_frames = False  # every frame counts for the stall and nothing-left rules

    def __init__(
        self, ctx: PluginContext, truth_file: str = "", stall_frames: int = 0, frames_file: str = ""
    ) -> None:
        self.ctx = ctx
        self.truth_file = Path(truth_file) if truth_file else None
        self.frames_file = Path(frames_file) if frames_file else None
        self.frames = 0  # this collection's frames, earlier attempts included
        self.stall_frames = int(stall_frames)
        self.since_sample = 0
        self.settings: CollectConfig = config_mod.from_dict(ctx.config).section("collect")
        cal_path = self.settings.object_calibration
        self.calibration = ObjectCalibration.load(cal_path) if cal_path else None
        centre = (
            self.calibration.ball_centre_object
            if self.calibration is not None
            else np.asarray(self.settings.ball_centre_m, dtype=np.float64)
        )
        self.balls = self.settings.build_balls(centre)
        self.rig_name: str | None = None
        self.no_hint = 0
        self.hinted_shell_m: float | None = None  # the shell the last hint pointed into
        self.skipped_shells: list[float] = []
        self.reason: str | None = None
        self.labels = 0
        self._fh: Any = None

    # -- sink --------------------------------------------------------------------------

    def open(self, info: SessionInfo) -> None:
        self.rig_name = info.rig.name if info.rig is not None else None
        if info.resume and info.out_dir is not None:
            from edge.dataset import MANIFEST_NAME, Dataset

            if (Path(info.out_dir) / MANIFEST_NAME).exists():
                for s in Dataset.open(info.out_dir).samples():
                    self.balls.add_position(s.pose.position)
        if self.frames_file is not None and info.resume:
            self.frames = frames_counted(self.frames_file)
        if self.truth_file is not None:
            self.truth_file.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.truth_file, "a" if info.resume else "w")  # noqa: SIM115 (closed in close)
        self._check()

    def on_frame(self, frame: Frame, result: FrameResult) -> None:
        self.frames += 1
        if self.frames % FRAMES_EVERY == 0:
            self._write_frames()
        if self.reason is not None:
            return
        self.since_sample = 0 if result.sample is not None else self.since_sample + 1
        if result.hint is not None:
            self.hinted_shell_m = float(result.hint.shell_m)
        if 0 < self.stall_frames <= self.since_sample and not self._skip_stalled_shell():
            self._stop(f"no new sample in {self.stall_frames} frames")
        if "distance_m" not in result.metrics:  # no located camera: the hint says nothing
            return
        self.no_hint = self.no_hint + 1 if result.hint is None else 0
        if self.no_hint >= NOTHING_LEFT_FRAMES:
            self._stop("nothing left to cover that the hint could point at")

    def on_sample(self, sample: Sample, frame: Frame) -> None:
        self.balls.add_position(sample.pose.position)
        self._record_label(sample, frame)
        self._check()

    def close(self, summary: SessionSummary) -> None:
        self._write_frames()
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        summary.extra["goal"] = self.reason or "not reached"

    def _write_frames(self) -> None:
        if self.frames_file is not None:
            write_json_atomic(self.frames_file, {"frames": self.frames})

    # -- goal --------------------------------------------------------------------------

    def coverage(self) -> dict[str, float]:
        """Coverage (0 … 1) per shell key, as this sink counts it."""
        return {k: v["coverage"] for k, v in self.balls.coverage().items()}

    def _check(self) -> None:
        """Stop once every shell is at the goal or was given up (``skip_shell``): nothing
        is left that the hint would send the operator to."""
        goal = self.settings.goal_coverage
        if self.reason is not None:
            return
        if all(b.coverage >= goal or b.radius_m in self.skipped_shells for b in self.balls.balls):
            given_up = ", ".join(f"{r:g} m" for r in self.skipped_shells)
            self._stop(f"coverage goal {goal:g} reached on every shell"
                       + (f" but the one(s) given up ({given_up})" if given_up else ""))  # fmt: skip

    def _skip_stalled_shell(self) -> bool:
        """On a stall: give up the hinted shell if another one is still below the goal
        (and not given up before); True if it did (the stall count starts again)."""
        stalled = self.hinted_shell_m
        goal = self.settings.goal_coverage
        others = [b.radius_m for b in self.balls.balls
                  if b.coverage < goal and b.radius_m != stalled
                  and b.radius_m not in self.skipped_shells]  # fmt: skip
        if stalled is None or not others or self.ctx.control is None:
            return False
        self.skipped_shells.append(stalled)
        self.since_sample = 0
        log.info("new-object: no new sample in %d frames on the %g m shell; sending the "
                 "operator on (%s)", self.stall_frames, stalled, self.coverage())  # fmt: skip
        self.ctx.control.submit(Command("skip_shell", {"shell_m": stalled}, source=SINK_NAME))
        return True

    def _stop(self, reason: str) -> None:
        self.reason = reason
        log.info("new-object: %s (%s); ending the collection", reason, self.coverage())
        if self.ctx.control is not None:
            self.ctx.control.submit(Command("stop", source=SINK_NAME))

    # -- labels ------------------------------------------------------------------------

    def _record_label(self, sample: Sample, frame: Frame) -> None:
        true = true_camera_pose(frame, self.rig_name or "")
        if self._fh is None or true is None:
            return
        if sample.pose_frame == "object" and self.calibration is not None:
            true = self.calibration.to_object(true)
        rec = {
            "frame_index": sample.frame_index,
            "shell_m": sample.shell_m,
            "position_error_mm": 1000.0
            * geometry.translation_error(sample.pose.position, true.position),
            "rotation_error_deg": geometry.rotation_error_deg(
                sample.pose.quaternion, true.quaternion
            ),
            # the truth itself (mm, the sample's frame), for label sets made later (the
            # feature map's refined poses)
            "true_pose_mm": [float(v) for v in true.as_vector("mm")],
        }
        self._fh.write(json.dumps(rec) + "\n")
        self._fh.flush()
        self.labels += 1


def true_camera_pose(frame: Frame, rig: str) -> CameraPose | None:
    """The camera's true pose in rig ``rig``'s MCS (metres), where the frame's source knows
    it (the simulator: ``frame.truth["rigs"][rig]["camera_pose_mcs"]``); None otherwise."""
    truth = (frame.truth or {}).get("rigs", {}).get(rig, {})
    vec = truth.get("camera_pose_mcs") if isinstance(truth, dict) else None
    if vec is None:
        return None
    v = np.asarray(vec, dtype=np.float64)
    return CameraPose(position=v[:3], quaternion=v[3:])


def goal_sink(
    ctx: PluginContext, truth_file: str = "", stall_frames: int = 0, frames_file: str = ""
) -> GoalSink:
    return GoalSink(ctx, truth_file=truth_file, stall_frames=stall_frames, frames_file=frames_file)


@hookimpl
def watchpose_register_sinks() -> list[Registration]:
    return [Registration(SINK_NAME, goal_sink, "ends a new-object collection at its goal")]


def register(host: PluginHost) -> None:
    """Make the ``new-object-goal`` sink (this module's hook) available on ``host``."""
    if SINK_NAME not in host.available("sink"):
        host.register(sys.modules[__name__], name=SINK_NAME)
