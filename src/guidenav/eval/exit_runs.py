"""How each way a repeat ends or stops brings the robot to rest, measured on the live loop.

Each run is the live loop itself (``repeat.loop.RepeatLoop``: its ticks, the safety watchdog's
thread, ``SafeDriver.close``) on null perception (every frame looks like the route ahead, so
the robot drives at speed) and a robot that records each command with the monotonic time it
was sent. Once at speed, the run ends or stops one way (``CAUSES``). For each: the last command,
the deceleration profile (the peak deceleration between consecutive commands over the real
time between them) and the pairs that stepped: changed faster than the speed profile's
deceleration (or the acceleration limit, speeding up) allows over that time, plus
``SEND_JITTER_S`` of scheduling jitter, by more than ``STEP_FLOOR_MPS``. Only the e-stop may step.

``run_slow_ticks`` is the same harness under load: from some tick on, every tick takes longer
(the pose stage sleeps), optionally with a busy process on every core besides; it records the
speed trace, the saw-teeth in it and what was said.

The numbers vary a little from run to run (thread timing); what must hold is checked by
``tests/repeat/test_loop_stops.py`` and ``tests/control/test_driver_stops.py``, which use this
harness. ``python experiments/exit_table.py`` runs every cause and writes docs/SAFETY.md's
exit table (docs/results/safety_exit_table.json and safety_cpu_load.json).
"""

from __future__ import annotations

import io
import os
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field

import numpy as np

from guidenav.control.controller import Controller, ControllerConfig
from guidenav.control.safe_driver import SafeDriver
from guidenav.control.safety import SafetyConfig, SafetyLayer
from guidenav.control.speed_profile import SpeedProfileConfig
from guidenav.repeat.loop import LoopConfig, RepeatLoop
from guidenav.repeat.parts import RouteContext
from guidenav.repeat.pipeline import RepeatPipeline
from guidenav.traveller.announcer import Announcer
from guidenav.traveller.commands import TravellerCommand, TravellerControl
from guidenav.types import Belief, Command, Frame, LocalizerState, Pose2D, PoseEstimate, ScaleSource

RATE_HZ = 50.0  # the loop's rate in these runs: fast enough for many commands per stop
AT_SPEED_TICK = 60  # the tick at which each run's cause strikes (the robot is at its top speed)
AFTER_TICKS = 40  # how long a run goes on after a cause that does not end it, before "stop"
# scheduling slack between a thread's clock reading and its send: twice Python's thread switch
# interval (5 ms), the longest the other thread may run in between
SEND_JITTER_S = 0.010
# a change of speed between two commands smaller than this is no step: below what a base's
# velocity loop resolves, and far below what a traveller feels through the harness. Two threads'
# commands (the watchdog's and the loop's after a stall) can come a fraction of a millisecond
# apart with a few mm/s between them, which no deceleration limit over that time allows
STEP_FLOOR_MPS = 0.01
STALL_S = 1.0  # the watchdog stall: one frame stuck this long in the pose stage
# quick acceleration (within the settings' range) so that each run is at top speed in a fraction of a second
SAFETY = SafetyConfig(accel_v=3.0)
CONTROLLER = ControllerConfig(accel_v=3.0)
# ... and a quick start (the speed profile's jerk at its top); every stop keeps its 0.5 m/s^2
PROFILE = SpeedProfileConfig(jerk=10.0)
CAUSES = (
    "normal end",
    "Ctrl-C",
    "SIGTERM",
    "exception",
    "camera dies",
    "stale odometry",
    "watchdog stall",
    "e-stop",
)


@dataclass(frozen=True)
class Sent:
    t: float  # monotonic
    kind: str  # send | stop
    v: float
    w: float
    reason: str


class RecordingRobot:
    """Records every command with the time it was sent; nothing moves."""

    name = "recording"
    command_timeout_s = None
    timeout_note = "nothing moves"

    def __init__(self) -> None:
        self.sent: list[Sent] = []

    def send(self, cmd: Command) -> None:
        self.sent.append(Sent(time.monotonic(), "send", cmd.v, cmd.w, cmd.reason))

    def stop(self) -> None:
        self.sent.append(Sent(time.monotonic(), "stop", 0.0, 0.0, "stop"))

    def state(self) -> None:
        """Reports no state: its commands are trusted as sent (as the null robot's)."""
        return None

    def close(self) -> None:
        """Nothing to release."""


class _SameView:
    """Null perception: every frame is the same view of the route ahead."""

    def describe(self, images: list[np.ndarray]) -> np.ndarray:
        return np.ones((len(images), 4), np.float32)


class _Tracking:
    def update(self, descriptor: np.ndarray, odom_delta_m: float | None = None) -> Belief:
        return Belief(node=3, confidence=0.9, state=LocalizerState.TRACKING, subgoal=5)


class _Ahead:
    """The subgoal straight ahead; ``stall_at`` / ``fail_at``: the frame on which it sleeps
    ``STALL_S`` (a stuck perception stage) or raises (a bug); ``slow_from``: from that frame on
    each estimate takes ``slow_s``."""

    def __init__(
        self,
        stall_at: int | None = None,
        fail_at: int | None = None,
        slow_from: int | None = None,
        slow_s: float = 0.0,
    ) -> None:
        self.calls, self.stall_at, self.fail_at = 0, stall_at, fail_at
        self.slow_from, self.slow_s = slow_from, slow_s

    def estimate(self, current_image: np.ndarray, keyframe_index: int, scale_hint_m: float | None = None):
        self.calls += 1
        if self.calls == self.stall_at:
            time.sleep(STALL_S)
        if self.slow_from is not None and self.calls >= self.slow_from:
            time.sleep(self.slow_s)
        if self.calls == self.fail_at:
            raise RuntimeError("a pose stage bug")
        return PoseEstimate(True, Pose2D(3.0, 0.0, 0.0), ScaleSource.ODOMETRY, inliers=80)


class _Camera:
    """Frames at ``fps`` until ``frames`` (None: no end); ``dies_at``: from that frame on it hangs,
    delivering nothing; ``odometry_until``: frames carry odometry up to there (the source says it
    supplies odometry where this is set)."""

    def __init__(
        self, fps: float, frames: int | None, dies_at: int | None = None, odometry_until: int | None = None
    ) -> None:
        self.fps, self.frames, self.dies_at, self.odometry_until = fps, frames, dies_at, odometry_until
        self.provides_odometry = odometry_until is not None
        self.provides_depth = False
        self.stamp_clock = "monotonic"
        self.halted = threading.Event()

    def __iter__(self) -> Iterator[Frame]:
        i = 0
        while self.frames is None or i < self.frames:
            if self.halted.wait(1.0 / self.fps):
                return
            if self.dies_at is not None and i >= self.dies_at:
                continue  # hung: nothing comes
            has_odometry = self.odometry_until is not None and i < self.odometry_until
            odometry = Pose2D(0.01 * i, 0.0, 0.0) if has_odometry else None
            yield Frame(np.full((24, 32, 3), 128, np.uint8), time.monotonic(), i, odometry)
            i += 1


class _Script:
    """Traveller commands by the loop's tick (its own polls only: the watchdog's thread polls
    for the e-stop and gets nothing here); ``signal_at``: send this process SIGTERM then."""

    def __init__(
        self, plan: dict[int, TravellerCommand], interrupt_at: int | None = None, signal_at: int | None = None
    ) -> None:
        self.plan, self.interrupt_at, self.signal_at = dict(plan), interrupt_at, signal_at
        self.polls = 0

    def poll(self) -> list[TravellerCommand]:
        if threading.current_thread() is not threading.main_thread():
            return []
        self.polls += 1
        if self.polls == self.interrupt_at:
            raise KeyboardInterrupt
        if self.polls == self.signal_at:
            os.kill(os.getpid(), signal.SIGTERM)
        cmd = self.plan.pop(self.polls, None)
        return [cmd] if cmd else []

    def close(self) -> None:
        """Nothing to release."""


class CountingAnnouncer:
    """Keeps what was said, in order."""

    def __init__(self) -> None:
        self.said: list[str] = []

    def announce(self, event: str) -> None:
        self.said.append(event)

    def close(self) -> None:
        """Nothing to release."""


def null_pipeline(
    robot: RecordingRobot,
    pose: _Ahead | None = None,
    safety: SafetyConfig = SAFETY,
    controller: ControllerConfig = CONTROLLER,
    profile: SpeedProfileConfig = PROFILE,
) -> RepeatPipeline:
    route = RouteContext(np.arange(10, dtype=float) * 1.5, None, (32, 24))
    driver = SafeDriver(robot, SafetyLayer(safety, profile))
    return RepeatPipeline(_SameView(), _Tracking(), pose or _Ahead(), Controller(controller), driver, route)


@dataclass
class ExitRun:
    cause: str
    exit: str  # the loop's exit reason, or the exception that ended it
    sent: list[Sent]
    said: list[str]
    peak_speed_mps: float = 0.0
    last: dict = field(default_factory=dict)
    stop_s: float = 0.0  # from the last command at speed to the first zero
    decel_mps2: float = 0.0  # that speed over that time: the stop's mean deceleration
    peak_pair_decel_mps2: float = 0.0  # the largest between two consecutive commands, over their real time
    steps: list[dict] = field(default_factory=list)  # pairs faster than the limits allow

    def summary(self) -> dict:
        out = asdict(self)
        out.pop("sent")
        out["commands"] = len(self.sent)
        out["speed_trace_mps"] = [round(s.v, 3) for s in self.sent]
        return out


def pair_steps(
    sent: list[Sent], config: SafetyConfig = SAFETY, profile: SpeedProfileConfig = PROFILE
) -> list[dict]:
    """Consecutive commands whose change in v exceeds what the limits allow over the real time
    between them (slowing: the speed profile's deceleration; speeding up: the acceleration limit)."""
    steps = []
    decel = min(profile.decel_max, config.decel_v)
    for a, b in zip(sent, sent[1:], strict=False):
        dt = max(0.0, b.t - a.t) + SEND_JITTER_S
        dv = abs(b.v) - abs(a.v)
        allowed = config.accel_v * dt if dv > 0 else decel * dt
        if abs(dv) > max(allowed, STEP_FLOOR_MPS) or abs(b.w - a.w) > config.decel_w * dt + 1e-9:
            steps.append(
                {
                    "from_mps": round(a.v, 3),
                    "to_mps": round(b.v, 3),
                    "dt_s": round(b.t - a.t, 4),
                    "reason": b.reason,
                }
            )
    return steps


def _profile(run: ExitRun) -> ExitRun:
    """The last command, the stop from the top speed (its start: the last command before the
    speed fell for good to the first zero), and the pairs that stepped."""
    sent = run.sent
    if not sent:
        return run
    run.last = {"kind": sent[-1].kind, "v_mps": sent[-1].v, "w_radps": sent[-1].w}
    peak = max(range(len(sent)), key=lambda i: sent[i].v)
    run.peak_speed_mps = round(sent[peak].v, 3)
    zero = next((j for j in range(peak, len(sent)) if sent[j].v == 0.0), None)
    if zero is not None:
        start = max(k for k in range(peak, zero) if k == peak or sent[k].v >= sent[k - 1].v)
        run.stop_s = round(sent[zero].t - sent[start].t, 3)
        run.decel_mps2 = round(sent[start].v / max(run.stop_s, 1e-6), 2)
        pairs = zip(sent[start:zero], sent[start + 1 : zero + 1], strict=True)
        run.peak_pair_decel_mps2 = round(max((a.v - b.v) / max(b.t - a.t, 1e-6) for a, b in pairs), 2)
    run.steps = pair_steps(sent)
    return run


def run_exit(cause: str) -> ExitRun:
    """One run of the live loop that ``cause`` ends or stops (``CAUSES``)."""
    if cause not in CAUSES:
        raise ValueError(f"unknown cause {cause!r}; known: {', '.join(CAUSES)}")
    robot = RecordingRobot()
    n = AT_SPEED_TICK
    stop = {n + AFTER_TICKS: TravellerCommand.STOP}
    pose = _Ahead(
        stall_at=n if cause == "watchdog stall" else None, fail_at=n if cause == "exception" else None
    )
    fps = RATE_HZ  # one frame per tick
    camera = {
        "normal end": _Camera(fps, frames=n),
        "camera dies": _Camera(fps, None, dies_at=n),
        "stale odometry": _Camera(fps, None, odometry_until=n),
    }.get(cause, _Camera(fps, None))
    script = {
        "Ctrl-C": _Script({}, interrupt_at=n),
        "SIGTERM": _Script({}, signal_at=n),
        "e-stop": _Script({n: TravellerCommand.ESTOP, **stop}),
        "normal end": _Script({}),
    }.get(cause, _Script(stop))
    said = CountingAnnouncer()
    announcer: Announcer = said
    loop = RepeatLoop(
        null_pipeline(robot, pose),
        camera,
        announcer,
        TravellerControl([script], wait_for_start=False),
        LoopConfig(rate_hz=RATE_HZ, wind_down_s=3.0),
        out=io.StringIO(),
    )
    previous = signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
    try:
        loop.run()
        ended = loop.exit_reason
    except KeyboardInterrupt:
        ended = "interrupted"
    except RuntimeError as exc:
        ended = f"{type(exc).__name__}: {exc}"
    finally:
        signal.signal(signal.SIGTERM, previous)
        camera.halted.set()
    return _profile(ExitRun(cause, ended, robot.sent, said.said))


def _sigterm_as_interrupt(signum, frame) -> None:
    """As ``guidenav repeat`` does (commands.repeat): SIGTERM unwinds like Ctrl-C."""
    raise KeyboardInterrupt


SAW_AMPLITUDE_MPS = 0.05  # a fall and a rise both larger than this make one saw-tooth (not tick jitter)


def saw_teeth(speeds: list[float], amplitude: float = SAW_AMPLITUDE_MPS) -> int:
    """How often the speed fell by more than ``amplitude`` and then rose again by more than it."""
    teeth, peak, trough = 0, speeds[0] if speeds else 0.0, None
    for v in speeds:
        if trough is None:
            peak = max(peak, v)
            if peak - v > amplitude:
                trough = v
        else:
            trough = min(trough, v)
            if v - trough > amplitude:
                teeth, peak, trough = teeth + 1, v, None
    return teeth


@dataclass
class LoadRun:
    tick_s: float  # each slow tick's length
    busy_processes: int
    rate_hz: float
    accel_v: float  # the acceleration limit of the run (safety and controller)
    speed_trace_mps: list[float]
    said: list[str]
    problems_said: int  # announcements of problems (repeat.loop.PROBLEMS)
    saw_teeth: int
    speed_at_end_mps: float


def run_slow_ticks(
    tick_s: float,
    rate_hz: float = 10.0,
    fast_ticks: int = 8,
    slow_ticks: int = 10,
    busy: int = 0,
    accel_v: float = SAFETY.accel_v,
) -> LoadRun:
    """The live loop at ``rate_hz``: ``fast_ticks`` at its period (up to speed), then
    ``slow_ticks`` of ``tick_s`` each; ``busy``: that many processes spinning meanwhile;
    ``accel_v``: the acceleration limit (the default's 0.5 m/s² needs ``fast_ticks`` of 2 s)."""
    from guidenav.repeat.loop import PROBLEMS

    robot = RecordingRobot()
    pose = _Ahead(slow_from=fast_ticks, slow_s=tick_s)
    camera = _Camera(30.0, None)
    said = CountingAnnouncer()
    end = fast_ticks + slow_ticks
    safety, controller = SafetyConfig(accel_v=accel_v), ControllerConfig(accel_v=accel_v)
    loop = RepeatLoop(
        null_pipeline(robot, pose, safety, controller),
        camera,
        said,
        TravellerControl([_Script({end: TravellerCommand.STOP})], wait_for_start=False),
        LoopConfig(rate_hz=rate_hz),
        out=io.StringIO(),
    )
    spinners = [_spin() for _ in range(busy)]
    try:
        loop.run()
    finally:
        camera.halted.set()
        for proc in spinners:
            proc.kill()
            proc.wait()
    moving = [s.v for s in robot.sent if s.kind == "send"]
    stop_at = next((i for i, s in enumerate(robot.sent) if s.reason in ("paused", "closing")), len(moving))
    trace = moving[:stop_at]  # up to the traveller's stop, whose wind-down is no load's doing
    return LoadRun(
        tick_s,
        busy,
        rate_hz,
        accel_v,
        [round(v, 3) for v in trace],
        said.said,
        sum(1 for e in said.said if e in PROBLEMS),
        saw_teeth(trace),
        round(trace[-1], 3) if trace else 0.0,
    )


def _spin():
    import subprocess
    import sys

    return subprocess.Popen([sys.executable, "-c", "while True: pass"])
