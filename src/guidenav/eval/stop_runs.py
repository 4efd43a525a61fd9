"""Each stop cause, once, from walking pace: the peak deceleration and jerk of the commands sent.

Each run is the safety layer and the driver that every repeat sends through
(``control.safe_driver.SafeDriver``), ticked at the controller's rate on a simulated clock, a
proposal at the top speed on every tick (the path follower's, smooth), with a robot that
records what it is sent. Once at speed, one cause strikes (``CAUSES``): the traveller's pause
(which is also how the live loop winds down at ``--max-seconds``, the end of the source and the
traveller's ``stop``), the end of the route, LOST, a stale camera, and the rest of the safety
layer's stops; the curb stop is the path follower's own speed profile braking onto a stop
point; ``close`` (Ctrl-C, SIGTERM, an exception) ramps on the real clock. The peaks come from
the command stream at the rate it was sent (finite differences of speed over the time between
commands), from the tick the cause struck until the robot stands.

``EMERGENCY_CAUSES`` (the e-stop, an obstacle at arm's length) may exceed the speed profile;
``tests/control/test_stop_profile.py`` checks that every other cause keeps within it, and
``experiments/stop_table.py`` prints the table.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from guidenav.control.safe_driver import SafeDriver
from guidenav.control.safety import SafetyConfig, SafetyInputs, SafetyLayer, SensorChecks
from guidenav.control.speed_profile import SpeedGovernor, SpeedLimit, SpeedProfileConfig
from guidenav.types import Command, LocalizerState

RATE_HZ = 10.0  # the live loop's default control rate
CRUISE_S = 4.0  # at the top speed by then (the start is jerk-limited too)
AFTER_S = 9.0  # long enough for any stop from the top speed (the curb's is planned at speed.plan_decel)
CURB_AHEAD_M = 4.0  # the curb stop point, this far ahead when the run is at speed
CAUSES = (
    "time limit / traveller's stop / pause",
    "end of route",
    "curb stop",
    "lost",
    "stale",
    "stale_odometry",
    "no_depth",
    "deadman",
    "nonfinite",
    "invalid_pose",
    "path_blocked",
    "close (Ctrl-C, SIGTERM, an exception)",
    "path_blocked, close",
    "estop",
)
EMERGENCY_CAUSES = ("path_blocked, close", "estop")


class RecordingRobot:
    """Keeps every command with the time it was sent on the run's clock."""

    name = "recording"
    command_timeout_s = None

    def __init__(self, clock) -> None:
        self.clock = clock
        self.sent: list[tuple[float, float, str]] = []  # (t, v, reason)

    def send(self, cmd: Command) -> None:
        self.sent.append((self.clock(), cmd.v, cmd.reason))

    def stop(self) -> None:
        self.sent.append((self.clock(), 0.0, "stop"))

    def state(self) -> None:
        """Reports no state (commands are trusted as sent)."""
        return None

    def close(self) -> None:
        """Nothing to release."""


@dataclass(frozen=True)
class StopRun:
    cause: str
    from_mps: float  # the speed when the cause struck
    stop_s: float  # from then until the first zero command
    peak_decel_mps2: float
    peak_jerk_mps3: float
    reasons: tuple[str, ...]  # the command reasons sent during the stop, in order, each once
    emergency: bool  # allowed to exceed the speed profile


def peaks(t: np.ndarray, v: np.ndarray, rate_hz: float = RATE_HZ) -> tuple[float, float]:
    """(peak deceleration, peak |jerk|) of the speeds ``v`` sent at times ``t``, at the controller
    rate: a stream sent faster (``close``'s 50 Hz on the real clock, whose thread-switch jitter
    of a millisecond or two alone makes metres per second cubed of a second difference) is read
    at ``rate_hz``, the speed between two commands interpolated."""
    dt = np.diff(t)
    keep = dt > 1e-6
    t, v = np.concatenate([t[:1], t[1:][keep]]), np.concatenate([v[:1], v[1:][keep]])
    if len(t) > 1 and np.median(np.diff(t)) < 0.5 / rate_hz:
        grid = np.arange(t[0], t[-1] + 0.5 / rate_hz, 1.0 / rate_hz)
        t, v = grid, np.interp(grid, t, v)
    if len(t) < 3:
        return 0.0, 0.0
    dt = np.diff(t)
    accel = np.diff(v) / dt
    jerk = np.diff(accel) / dt[1:]
    return float(max(0.0, -accel.min())), float(np.abs(jerk).max())


def _inputs(cause: str, struck: bool, obstacle_m: float) -> tuple[SafetyInputs, bool]:
    """This tick's inputs, and whether it has a fresh frame."""
    fresh = not (struck and cause == "stale")
    sensors = SensorChecks(
        odometry_fresh=not (struck and cause == "stale_odometry"),
        depth_present=not (struck and cause == "no_depth"),
        deadman=struck and cause == "deadman",
    )
    return SafetyInputs(
        fresh_frame=fresh,
        localizer_state=LocalizerState.LOST if struck and cause == "lost" else LocalizerState.TRACKING,
        goal_reached=struck and cause == "end of route",
        pose_valid=not (struck and cause == "invalid_pose"),
        paused=struck and cause.startswith("time limit"),
        obstacle_m=obstacle_m,
        sensors=sensors,
    ), fresh


def run_stop(
    cause: str, safety: SafetyConfig | None = None, profile: SpeedProfileConfig | None = None
) -> StopRun:
    """Drive at the top speed, then let ``cause`` strike; the stop's figures."""
    safety, profile = safety or SafetyConfig(), profile or SpeedProfileConfig()
    clock = [0.0]
    robot = RecordingRobot(lambda: clock[0])
    driver = SafeDriver(robot, SafetyLayer(safety, profile))
    governor = SpeedGovernor(profile)  # the path follower's speed profile, for the curb stop
    dt, along, struck_at, sent_at = 1.0 / RATE_HZ, 0.0, None, 0
    curb_at = person_at = math.inf
    for k in range(int((CRUISE_S + AFTER_S) * RATE_HZ)):
        now = clock[0] = k * dt
        struck = now >= CRUISE_S
        if struck and struck_at is None:
            struck_at, sent_at = now, len(robot.sent)
            if cause == "estop":
                driver.estop()
            curb_at = along + CURB_AHEAD_M if cause == "curb stop" else math.inf
            person_at = along + (0.4 if cause == "path_blocked, close" else CURB_AHEAD_M)
            if cause.startswith("close"):
                break
        limits = [SpeedLimit(curb_at - along, 0.0)] if math.isfinite(curb_at) else []
        v = governor.speed(safety.v_max, limits, dt)
        proposal = Command(math.nan if struck and cause == "nonfinite" else v, 0.0, "follow")
        obstacle = person_at - along if cause.startswith("path_blocked") else math.inf
        inputs, fresh = _inputs(cause, struck, obstacle)
        driven = driver.drive(proposal if fresh else None, inputs, now).command
        last_tick, last_real = now, time.monotonic()
        along += driven.v * dt
        if abs(driven.v - governor.v) > 0.05:
            governor.reset(driven.v)
    assert struck_at is not None
    if cause.startswith("close"):  # close() ramps on the real clock, from the last tick on
        robot.clock = lambda: last_tick + time.monotonic() - last_real
    driver.close()
    return _summary(cause, robot.sent, sent_at, struck_at)


def _summary(cause: str, sent: list[tuple[float, float, str]], start: int, struck_at: float) -> StopRun:
    before = sent[start - 1][1] if start > 0 else 0.0
    t = np.array([s[0] for s in sent[max(0, start - 2) :]])
    v = np.array([s[1] for s in sent[max(0, start - 2) :]])
    zero = next((s[0] for s in sent[start:] if s[1] == 0.0), math.nan)
    decel, jerk = peaks(t, v)
    reasons: list[str] = []
    for s in sent[start:]:
        if s[2] not in reasons:
            reasons.append(s[2])
    return StopRun(
        cause,
        round(before, 3),
        round(zero - struck_at, 2),
        round(decel, 3),
        round(jerk, 3),
        tuple(reasons),
        cause in EMERGENCY_CAUSES,
    )


def reason_family(reason: str) -> str:
    """A command reason's cause: its first part (``pursuit+stop_ahead`` -> ``pursuit``)."""
    return reason.split(";")[0].split("+")[0].split(":")[0].strip() or "none"


def peaks_by_reason(t: np.ndarray, v: np.ndarray, reasons: list[str]) -> dict[str, dict[str, float]]:
    """Peak deceleration and |jerk| of the commanded speed per command reason: each tick's
    acceleration (from the tick before) and jerk count for the reason of the command sent then."""
    dt = np.diff(t)
    accel = np.diff(v) / np.where(dt > 1e-6, dt, np.inf)
    jerk = np.diff(accel) / np.where(dt[1:] > 1e-6, dt[1:], np.inf)
    out: dict[str, dict[str, float]] = {}
    for k in range(1, len(t)):
        row = out.setdefault(
            reason_family(reasons[k]), {"peak_decel_mps2": 0.0, "peak_jerk_mps3": 0.0, "ticks": 0}
        )
        row["ticks"] += 1
        row["peak_decel_mps2"] = round(max(row["peak_decel_mps2"], -float(accel[k - 1])), 3)
        if k >= 2:
            row["peak_jerk_mps3"] = round(max(row["peak_jerk_mps3"], abs(float(jerk[k - 2]))), 3)
    return out


__all__ = [
    "CAUSES",
    "EMERGENCY_CAUSES",
    "RATE_HZ",
    "StopRun",
    "peaks",
    "peaks_by_reason",
    "reason_family",
    "run_stop",
]
