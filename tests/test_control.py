"""The command channel (edge.host.control) drives a real collection session on the
simulator: pause stops kept samples, resume restarts them, set λ takes effect on the next
frame, stop ends the session, every command is acknowledged, refusals say why."""

from __future__ import annotations

import threading
from concurrent.futures import Future

import pytest

from edge.collection.processor import CollectionProcessor
from edge.host import config as config_mod
from edge.host.control import Ack, Command, CommandRefused, ControlChannel
from edge.host.hookspecs import hookimpl
from edge.host.loop import Session
from edge.host.parts import build_parts
from edge.host.registry import PluginHost
from edge.host.session_info import FrameResult, SessionInfo
from edge.types import Frame, Tracking

FRAMES = 50


class Recording(CollectionProcessor):
    """The real collection processor, recording what it decided per frame."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.decisions: dict[int, tuple[str | None, bool]] = {}

    def process(self, frame: Frame, tracking: Tracking) -> FrameResult:
        r = super().process(frame, tracking)
        self.decisions[frame.index] = (r.rejected, r.sample is not None)
        return r


class Scripted:
    """Submits commands from the processing thread when given frames are tracked (so they
    are applied, deterministically, before the next frame)."""

    def __init__(self, session: Session, script: dict[int, Command]) -> None:
        self.session = session
        self.script = script
        self.futures: dict[int, Future[Ack]] = {}

    @hookimpl
    def watchpose_frame_tracked(self, frame: Frame, tracking: Tracking) -> None:
        if frame.index in self.script:
            self.futures[frame.index] = self.session.control.submit(self.script[frame.index])


def run_session(script: dict[int, Command], lam: float = 0.2) -> tuple[Session, Recording, dict]:
    host = PluginHost(load=["sim", "aruco"])
    cfg = config_mod.load(
        overrides=[
            'camera.sim.trajectory="random"',
            "camera.sim.seed=3",
            "camera.sim.width=640",
            "camera.sim.height=480",
            "camera.sim.auto_exposure=false",
            f"collect.lambdas=[{lam}]",
        ],
        **{"session.camera": "sim", "session.tracker": "aruco", "session.max_frames": FRAMES},
    )
    section = cfg.section("collect")
    made: list[Recording] = []

    def factory(info: SessionInfo) -> Recording:
        made.append(Recording(section, info.rig, info.intrinsics))
        return made[0]

    session = Session(host, cfg, build_parts(host, cfg), processor_factory=factory)
    scripted = Scripted(session, script)
    host.register(scripted, name="scripted")
    session.run()
    return session, made[0], {i: f.result(timeout=1) for i, f in scripted.futures.items()}


def kept(proc: Recording, frames: range) -> list[int]:
    return [i for i in frames if proc.decisions.get(i, (None, False))[1]]


# One session runs the whole script (λ starts at 2, the whole ball: after one kept
# viewpoint per ball every frame there is a λ reject).
SCRIPT = {
    3: Command("set_rho", {"value": 7}),
    4: Command("reset_shell", {"shell_m": 3.3}),
    5: Command("set_lambda", {"value": "abc"}),
    6: Command("fly"),
    9: Command("set_lambda", {"value": 0.0}, source="test"),
    19: Command("pause", source="test"),
    29: Command("resume", source="test"),
    44: Command("stop", source="test"),
}


@pytest.fixture(scope="module")
def scripted_run():
    return run_session(SCRIPT, lam=2.0)


def test_set_lambda_takes_effect_on_the_next_frame(scripted_run) -> None:
    _, proc, acks = scripted_run
    assert acks[9].ok and "every shell" in acks[9].message and acks[9].frame == 10
    before = [proc.decisions[i][0] for i in range(10)]
    after = [proc.decisions[i][0] for i in range(10, 20)]
    assert "lambda" in before
    assert "lambda" not in after
    assert kept(proc, range(10, 20)), "λ = 0 keeps every sharp tracked frame"
    assert all(b.lam == 0.0 for b in proc.balls.balls)


def test_pause_stops_kept_samples_and_resume_restarts_them(scripted_run) -> None:
    session, proc, acks = scripted_run
    assert acks[19].ok and acks[29].ok, acks
    assert acks[19].frame == 20 and acks[29].frame == 30  # applied before the next frame
    assert kept(proc, range(20, 30)) == []
    assert all(proc.decisions[i][0] == "paused" for i in range(20, 30))
    assert kept(proc, range(30, 45)), "nothing kept after resume"
    assert session.summary.rejected["paused"] == 10


def test_stop_ends_the_session_and_bad_commands_are_refused(scripted_run) -> None:
    session, _, acks = scripted_run
    assert not acks[3].ok and "(0, 1]" in acks[3].message
    assert not acks[4].ok and "no shell of 3.3 m" in acks[4].message
    assert not acks[5].ok and "must be a number" in acks[5].message
    assert not acks[6].ok and "unknown command 'fly'" in acks[6].message
    assert acks[44].ok
    m = session.summary
    # frames already queued when the stop arrived are still processed (a normal end)
    assert 45 <= m.processed < FRAMES and m.captured == m.processed + m.dropped
    assert m.end_reason == "stopped by command from test"
    logged = [c["command"] for c in m.extra["commands"]]
    assert logged == ["set_rho", "reset_shell", "set_lambda", "fly", "set_lambda", "pause",
                      "resume", "stop"]  # fmt: skip


def test_commands_from_another_thread_are_applied_between_frames() -> None:
    channel = ControlChannel()
    applied: list[str] = []
    futures = []

    def submit() -> None:
        futures.extend(channel.submit(Command("pause")) for _ in range(50))

    t = threading.Thread(target=submit)
    t.start()
    t.join()
    assert not any(f.done() for f in futures)  # nothing is applied until the loop drains
    acks = channel.drain(lambda c: applied.append(c.name) or "ok", frame=3)
    assert len(acks) == 50 and applied == ["pause"] * 50
    assert all(f.result(timeout=0).frame == 3 for f in futures)
    assert len(channel.acks) == 50


def test_skip_shell_sends_the_hint_to_another_shell(scripted_run) -> None:
    _, proc, _ = scripted_run
    cur = proc._hint_ball()
    shell = proc.balls.balls[cur].radius_m
    msg = proc.apply(Command("skip_shell", {"shell_m": shell}))
    assert "skipped" in msg and proc.hint_skipped[cur].all()
    assert proc.balls.balls[proc._hint_ball()].radius_m != shell
    with pytest.raises(CommandRefused, match="no shell of 3.3 m"):
        proc.apply(Command("skip_shell", {"shell_m": 3.3}))


def test_reset_shell_forgets_its_viewpoints(scripted_run) -> None:
    _, proc, _ = scripted_run
    ball = max(proc.balls.balls, key=lambda b: b.n_kept)
    assert ball.n_kept > 0 and ball.coverage > 0
    msg = proc.apply(Command("reset_shell", {"shell_m": ball.radius_m}))
    assert ball.n_kept == 0 and ball.coverage == 0 and "reset" in msg
