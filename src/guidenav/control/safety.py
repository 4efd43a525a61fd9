"""The safety layer: the only way a command reaches a robot.

Every command passes ``SafetyLayer.apply`` and only ``SafeDriver`` calls ``Robot.send``; the
repeat pipeline, the live loop and the simulator hold a ``SafeDriver``, never a bare robot.
The layer enforces, in this order of precedence:

- e-stop: latched until ``reset_estop()``; the output is zero at once (stopping now is the
  point, the robot's own deceleration does the rest);
- non-finite input anywhere (command, clock): treated as a stop, never passed on;
- stale frames: no fresh frame for ``stale_after_s`` -> emergency deceleration to zero;
- LOST localizer -> emergency deceleration to zero, reported once per episode;
- goal reached -> comfortable stop, latched (the route is done);
- path blocked (``control.path_blocked``: something in the walking corridor within the stop
  distance) -> never faster, braked onto it by the follower, and an emergency stop where it is
  close; held until the corridor has been clear for a while;
- paused by the traveller -> comfortable stop;
- N invalid pose estimates in a row -> speed scaled down linearly, zero at N;
- velocity clamp (one factor for v and w, so the arc is kept) and acceleration limits.

Apart from the e-stop no output changes faster than the acceleration limits allow, whatever
the input; the property tests in tests/control check exactly that.
"""

from __future__ import annotations

import atexit
import logging
import math
import threading
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from guidenav.config import check_ranges, setting
from guidenav.control.path_blocked import PathBlockedConfig, PathMonitor
from guidenav.control.smoothing import RateLimits, limit_rate, scale_to_limits
from guidenav.errors import GuideNavError
from guidenav.types import Command, LocalizerState

if TYPE_CHECKING:
    from guidenav.runtime.robots.base import Robot

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SafetyConfig:
    """Hard limits. They bound the controller's output whatever the controller is told.

    ``stop_decel_*`` is the emergency deceleration (stale camera, LOST, non-finite input): it
    brings 0.8 m/s to zero in 0.2 s, so that from the last frame the robot is commanded to
    stand still within 0.5 s (0.3 s to notice + 0.2 s to stop). Comfortable stops (paused,
    arrived, a run of bad poses) use ``decel_v``.
    """

    v_max: float = setting(0.8, gt=0)  # m/s
    v_reverse_max: float = setting(0.0, ge=0)  # m/s; a guide robot never backs into its traveller
    w_max: float = setting(0.8, gt=0)  # rad/s
    accel_v: float = setting(0.5, gt=0)  # m/s^2
    decel_v: float = setting(1.0, gt=0)  # m/s^2
    accel_w: float = setting(1.5, gt=0)  # rad/s^2
    decel_w: float = setting(2.0, gt=0)  # rad/s^2
    stop_decel_v: float = setting(4.0, gt=0)  # m/s^2
    stop_decel_w: float = setting(6.0, gt=0)  # rad/s^2
    stale_after_s: float = setting(0.3, gt=0)
    invalid_poses_to_stop: int = setting(5, ge=1)  # 0.5 s of bad estimates at 10 Hz
    max_dt_s: float = setting(0.3, gt=0)  # a longer gap between ticks is treated as this long (no big jumps)
    nominal_dt_s: float = setting(0.1, gt=0)
    path: PathBlockedConfig = field(default_factory=PathBlockedConfig)  # the path-blocked stop

    def __post_init__(self) -> None:
        check_ranges(self, "safety")
        if self.stop_decel_v < self.decel_v or self.stop_decel_w < self.decel_w:
            raise GuideNavError("safety.stop_decel_* must be at least the comfortable decel_*")

    def comfort_limits(self) -> RateLimits:
        return RateLimits(self.accel_v, self.decel_v, self.accel_w, self.decel_w)

    def emergency_limits(self) -> RateLimits:
        return RateLimits(self.accel_v, self.stop_decel_v, self.accel_w, self.stop_decel_w)


@dataclass(frozen=True)
class SafetyInputs:
    """What the safety layer needs to know about this tick besides the proposed command."""

    fresh_frame: bool = False
    localizer_state: LocalizerState | None = None
    goal_reached: bool = False
    pose_valid: bool = True
    paused: bool = False
    obstacle_m: float | None = None  # nearest obstacle in the walking corridor (inf: clear; None: unknown)


@dataclass(frozen=True)
class SafetyDecision:
    """The command actually sent, why, and the events that started this tick.

    Event kinds: ``estop``, ``nonfinite``, ``stale``, ``lost``, ``arrived``, ``invalid_pose``,
    ``path_blocked`` (and ``path_clear`` when that one ends).
    (``paused`` and ``no_frame_yet`` stop the robot too but are not reported.)
    Each is reported once when its condition starts, not on every tick it holds.
    """

    command: Command
    events: tuple[str, ...] = ()
    stopping: bool = False  # a stop condition holds (the command is zero or on its way there)


# Conditions that stop the robot but are not news: the traveller paused it themselves, or the
# camera has not delivered its first frame yet (announcing "camera stopped" at start is wrong).
_QUIET = ("paused", "no_frame_yet")


def _finite_command(cmd: Command | None) -> bool:
    return cmd is not None and math.isfinite(cmd.v) and math.isfinite(cmd.w)


class SafetyLayer:
    """Filters proposed commands. Deterministic given (proposal, inputs, now) sequences."""

    def __init__(self, config: SafetyConfig | None = None) -> None:
        self.config = config or SafetyConfig()
        self._last = Command.stop("start")
        self._last_now: float | None = None
        self._last_frame_at: float | None = None
        self._invalid_run = 0
        self._estop = False
        self._arrived = False
        self._active: set[str] = set()
        self.path = PathMonitor(self.config.path)
        self._obstacle_m = math.inf  # the latest obstacle distance in the corridor

    @property
    def last_command(self) -> Command:
        return self._last

    @property
    def estopped(self) -> bool:
        return self._estop

    def estop(self) -> None:
        self._estop = True

    def reset_estop(self) -> None:
        """The explicit reset an e-stop needs; nothing else clears it."""
        self._estop = False
        self._active.discard("estop")

    def reset_route(self) -> None:
        """Forget an arrival (a new route starts); the e-stop stays as it is."""
        self._arrived = False
        self._invalid_run = 0
        self._active.discard("arrived")
        self.path.reset()

    def _dt(self, now: float) -> float:
        cfg = self.config
        if self._last_now is None:
            return cfg.nominal_dt_s
        dt = now - self._last_now
        if not math.isfinite(dt) or dt < 0:
            return cfg.nominal_dt_s
        return min(dt, cfg.max_dt_s)

    def _conditions(self, proposal: Command | None, inputs: SafetyInputs, now: float) -> list[str]:
        """Stop conditions holding now, most urgent first; updates the frame clock and counters."""
        cfg = self.config
        held = []
        if self._estop:
            held.append("estop")
        if not math.isfinite(now) or (proposal is not None and not _finite_command(proposal)):
            held.append("nonfinite")
        if inputs.fresh_frame and math.isfinite(now):
            self._last_frame_at = now
        if self._last_frame_at is None:
            held.append("no_frame_yet")
        elif not math.isfinite(now) or now - self._last_frame_at > cfg.stale_after_s:
            held.append("stale")
        if inputs.localizer_state == LocalizerState.LOST:
            held.append("lost")
        if inputs.goal_reached:
            self._arrived = True
        if self._arrived:
            held.append("arrived")
        if inputs.fresh_frame:
            self._invalid_run = 0 if inputs.pose_valid else self._invalid_run + 1
        if self._invalid_run >= cfg.invalid_poses_to_stop:
            held.append("invalid_pose")
        if inputs.fresh_frame and inputs.obstacle_m is not None and math.isfinite(now):
            self._obstacle_m = inputs.obstacle_m
            self.path.update(inputs.obstacle_m, self._last.v, now)
        if self.path.blocked:
            held.append("path_blocked")
        if inputs.paused:
            held.append("paused")
        return held

    def apply(self, proposal: Command | None, inputs: SafetyInputs, now: float) -> SafetyDecision:
        """The command to send now.

        ``proposal`` None means "nothing new from the controller" (no fresh frame this tick):
        the last command is held, because a camera a little slower than the control rate
        must not make the robot brake and start on alternate ticks; the stale-frame watchdog
        bounds how long a command can be held.
        """
        cfg = self.config
        held = self._conditions(proposal, inputs, now)
        dt = self._dt(now) if math.isfinite(now) else cfg.nominal_dt_s
        if math.isfinite(now):
            self._last_now = now
        events = tuple(k for k in held if k not in self._active and k not in _QUIET)
        if "path_blocked" in self._active and "path_blocked" not in held:
            events += ("path_clear",)
        self._active = set(held)

        if "estop" in held:
            self._last = Command.stop("estop")
            return SafetyDecision(self._last, events, True)
        emergency = next((k for k in ("nonfinite", "no_frame_yet", "stale", "lost") if k in held), None)
        if emergency is not None:
            self._last = limit_rate(self._last, Command.stop(emergency), dt, cfg.emergency_limits())
            return SafetyDecision(self._last, events, True)
        if "path_blocked" in held and self._close_obstacle():  # before the gentle stops: none masks it
            self._last = limit_rate(self._last, Command.stop("obstacle"), dt, cfg.emergency_limits())
            return SafetyDecision(self._last, events, True)
        gentle = next((k for k in ("arrived", "invalid_pose", "paused") if k in held), None)
        if gentle is None and "path_blocked" in held:
            self._last = self._blocked(proposal, dt)
            return SafetyDecision(self._last, events, True)
        if gentle is not None:
            self._last = limit_rate(self._last, Command.stop(gentle), dt, cfg.comfort_limits())
            return SafetyDecision(self._last, events, True)
        if proposal is None:  # no new frame this tick: keep going until the watchdog says otherwise
            return SafetyDecision(self._last, events, False)

        v = min(max(proposal.v, -cfg.v_reverse_max), cfg.v_max)
        w = proposal.w
        if v != proposal.v and proposal.v != 0.0:  # keep the arc when v was clipped
            w = proposal.w * v / proposal.v
        v, w = scale_to_limits(v, w, max(cfg.v_max, cfg.v_reverse_max), cfg.w_max)
        reason = proposal.reason
        if self._invalid_run > 0:
            scale = 1.0 - self._invalid_run / cfg.invalid_poses_to_stop
            v, w = v * scale, w * scale
            reason = f"{reason}; slowing: {self._invalid_run} invalid poses"
        self._last = limit_rate(self._last, Command(v, w, reason), dt, cfg.comfort_limits())
        return SafetyDecision(self._last, events, False)


    def _close_obstacle(self) -> bool:
        """Something in the corridor closer than an emergency stop from this speed needs."""
        cfg = self.config
        return self._obstacle_m <= cfg.path.hard_stop_distance(self._last.v, cfg.stop_decel_v)

    def _blocked(self, proposal: Command | None, dt: float) -> Command:
        """The path is blocked: never faster than now, nor than the braking curve onto the
        obstacle's standoff allows, so the robot slows even where no follower brakes for it (the
        paper's subgoal steering, the start creep); the follower's own braking is followed where
        it comes sooner. A tick without a new proposal holds the speed as it stands."""
        cfg = self.config
        if proposal is None:
            return self._last
        if not _finite_command(proposal):
            return limit_rate(self._last, Command.stop("path_blocked"), dt, cfg.comfort_limits())
        room = self._obstacle_m - cfg.path.standoff_m
        cap = math.sqrt(2.0 * cfg.path.decel * max(0.0, room)) if math.isfinite(room) else math.inf
        v = max(0.0, min(proposal.v, self._last.v, cap))
        w = proposal.w * v / proposal.v if proposal.v > 1e-6 else 0.0
        return limit_rate(self._last, Command(v, w, "path_blocked"), dt, cfg.comfort_limits())


class SafeDriver:
    """Owns a robot and the safety layer in front of it; the only caller of ``Robot.send``.

    It also makes a dying process leave the robot stopped where Python still runs: ``close``
    sends a stop, and an ``atexit`` hook does the same if nobody called ``close``. A process
    killed outright (SIGKILL, power loss) cannot send anything; then the robot-side command
    timeout documented on each robot (``Robot.command_timeout_s``, docs/SAFETY.md) stops it.

    ``start_watchdog`` adds a thread for the live loop: if ``drive`` is not called for
    ``stale_after_s`` (perception stuck in one long frame, a hung camera driver inside the
    loop), the watchdog itself runs the safety layer with "no fresh frame" and sends its
    decelerating commands, so stopping never waits on the slowest stage.
    """

    def __init__(self, robot: Robot, safety: SafetyLayer | None = None) -> None:
        self._robot = robot
        self.safety = safety or SafetyLayer()
        self._closed = False
        self._lock = threading.RLock()
        self._last_drive_at: float | None = None
        self._pending_events: list[str] = []
        self._watchdog: threading.Thread | None = None
        self._halt = threading.Event()
        ref = weakref.ref(self)
        self._atexit = lambda: (d := ref()) is not None and d.close()
        atexit.register(self._atexit)

    @property
    def robot_name(self) -> str:
        return getattr(self._robot, "name", type(self._robot).__name__)

    def drive(self, proposal: Command | None, inputs: SafetyInputs, now: float) -> SafetyDecision:
        with self._lock:
            decision = self.safety.apply(proposal, inputs, now)
            # Wall time of the call, not ``now``: a loop whose ticks take 250 ms is slow but alive,
            # and the tick's ``now`` was taken before its perception ran.
            self._last_drive_at = time.monotonic()
            if self._pending_events:  # what the watchdog saw happen meanwhile
                events = tuple(self._pending_events) + decision.events
                decision = SafetyDecision(decision.command, events, decision.stopping)
                self._pending_events.clear()
            if not self._closed:
                self._robot.send(decision.command)
            return decision

    def start_watchdog(self, clock: Callable[[], float], period_s: float = 0.05) -> None:
        """Guard against ``drive`` not being called for ``stale_after_s`` of wall time.

        ``clock`` must be the clock whose readings ``drive`` gets as ``now``: the watchdog's
        own safety ticks must continue that timeline.
        """
        if self._watchdog is not None:
            return
        self._watchdog = threading.Thread(
            target=self._watch, args=(clock, period_s), name="guidenav-safety-watchdog", daemon=True
        )
        self._watchdog.start()

    def _watch(self, clock: Callable[[], float], period_s: float) -> None:
        while not self._halt.wait(period_s):
            with self._lock:
                if self._closed or self._last_drive_at is None:
                    continue
                if time.monotonic() - self._last_drive_at <= self.safety.config.stale_after_s:
                    continue
                decision = self.safety.apply(None, SafetyInputs(fresh_frame=False), clock())
                self._pending_events.extend(decision.events)
                self._robot.send(decision.command)

    def estop(self) -> None:
        """Latch the e-stop and command zero now, without waiting for the next tick."""
        with self._lock:
            self.safety.estop()
            if not self._closed:
                self._robot.stop()

    def close(self) -> None:
        """Stop the robot, then release it. Safe to call more than once."""
        self._halt.set()
        with self._lock:
            if self._closed:
                return
            self._closed = True
        atexit.unregister(self._atexit)
        if self._watchdog is not None and self._watchdog is not threading.current_thread():
            self._watchdog.join(timeout=1.0)
        try:
            self._robot.stop()
        except Exception:  # the robot link may already be gone; closing must still happen
            log.exception("sending the final stop to %s failed", self.robot_name)
        finally:
            self._robot.close()
