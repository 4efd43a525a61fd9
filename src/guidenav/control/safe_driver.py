"""The driver: the only caller of ``Robot.send``, with the stop path that does not wait on the loop.

``SafeDriver`` puts ``SafetyLayer`` (``control.safety``) and the robot's own state
(``control.robot_gate``) in front of a robot. Its watchdog thread keeps the robot safe when the
loop stalls, hears the e-stop on its own, and it and ``close`` bring the robot to rest by the
speed profile over the real elapsed time, never by a step; the e-stop alone is instant.
"""

from __future__ import annotations

import atexit
import logging
import threading
import time
import weakref
from collections.abc import Callable
from typing import TYPE_CHECKING

from guidenav.control.robot_gate import RobotGate
from guidenav.control.safety import SafetyDecision, SafetyInputs, SafetyLayer
from guidenav.control.speed_profile import profiled_stop_s
from guidenav.types import Command

if TYPE_CHECKING:
    from guidenav.robots.base import Robot

log = logging.getLogger(__name__)

# A ramp step (watchdog, close) is worth the real time since the previous command, at most the
# safety layer's ``max_dt_s``: the speed profile's step over it (at most decel_max * max_dt_s,
# 0.15 m/s) is what the robot would have felt had the loop not stalled, so a stall neither
# turns into a step nor leaves the robot braking slower than the profile in real time.
RAMP_MARGIN_S = 0.3  # close()'s ramp may take this much longer than the deceleration needs


class SafeDriver:
    """Owns a robot and the safety layer in front of it; the only caller of ``Robot.send``.

    It also makes a dying process leave the robot stopped where Python still runs: ``close``
    sends a stop, and an ``atexit`` hook does the same if nobody called ``close``. A process
    killed outright (SIGKILL, power loss) cannot send anything; then the robot-side command
    timeout documented on each robot (``Robot.command_timeout_s``, docs/SAFETY.md) stops it.

    ``start_watchdog`` adds a thread for the live loop: if ``drive`` is not called for
    ``stale_after_s`` (perception stuck in one long frame, a hung camera driver inside the
    loop), the watchdog itself runs the safety layer with "no fresh frame" and sends its
    decelerating commands, so stopping never waits on the slowest stage. It also polls the
    traveller's e-stop itself, and survives a robot that raises (logged; it keeps watching).

    Every stop but the e-stop is a ramp: the watchdog and ``close`` send a command every
    ``ramp_period_s``, each a step of the speed profile's stop over the real time since the
    previous command (at most ``safety.max_dt_s`` of it).

    Each ``drive`` first asks ``gate`` (``control.robot_gate``) about the robot's own state: a
    robot that may not move (fallen, on its remote, unsubscribed, silent) is braked to zero by
    the speed profile and held there, and when it may move again the ramp starts from its
    measured velocity. ``recover`` passes the traveller's "go" to a robot held that way.
    """

    def __init__(self, robot: Robot, safety: SafetyLayer | None = None) -> None:
        self._robot = robot
        self.safety = safety or SafetyLayer()
        self.gate = RobotGate(self.safety.config.robot_state)  # the robot's own state, before each command
        self._closed = False
        self._lock = threading.RLock()
        self._last_drive_at: float | None = None
        self._pending_events: list[str] = []
        self._watchdog: threading.Thread | None = None
        self._halt = threading.Event()
        self._last_sent_at: float | None = None  # monotonic, of the watchdog's or close()'s last command
        ref = weakref.ref(self)
        self._atexit = lambda: (d := ref()) is not None and d.close()
        atexit.register(self._atexit)

    @property
    def robot_name(self) -> str:
        return getattr(self._robot, "name", type(self._robot).__name__)

    def _apply_gated(self, proposal: Command | None, inputs: SafetyInputs, now: float) -> SafetyDecision:
        """The safety layer's decision, held at zero while the robot's state forbids motion.

        The layer still runs (its clocks, counters and events stay current). A held tick brakes
        from the previous command to zero by the speed profile, as a stale camera does (a robot
        that still follows commands, on a low battery or an error code, must not jolt the
        harness), and that becomes the layer's last command; the first tick the robot may
        move again starts the ramp from the robot's measured velocity (``control.robot_gate``).
        Call with the lock held.
        """
        verdict = self.gate.check(self._robot.state())
        if verdict.resume_from is not None:
            self.safety.seed_last_command(verdict.resume_from)
        safety = self.safety
        previous, accel, dt = safety.last_command, safety.last_acceleration, safety._dt(now)  # before apply
        decision = safety.apply(proposal, inputs, now)
        if verdict.ready:
            if not verdict.events:
                return decision
            return SafetyDecision(decision.command, decision.events + verdict.events, decision.stopping)
        if safety.estopped:
            held = decision.command  # zero at once, as the e-stop always is
        else:
            safety.seed_last_command(previous, accel)
            held = safety.ramp_down(dt, f"robot: {verdict.reason}")
        return SafetyDecision(held, decision.events + verdict.events, True)

    def recover(self) -> bool:
        """On the traveller's explicit "go": ask a robot that its state holds (fallen, lying,
        joint-locked) to stand ready again, where it can (the Go2's BalanceStand). True when it
        was asked. Never while e-stopped, never on its own: standing up beside a person is the
        traveller's call. The robot moves only once its state says ready."""
        with self._lock:
            stand = getattr(self._robot, "recover", None)
            if self._closed or self.safety.estopped or self.gate.held is None or stand is None:
                return False
            return bool(stand())

    def drive(self, proposal: Command | None, inputs: SafetyInputs, now: float) -> SafetyDecision:
        with self._lock:
            decision = self._apply_gated(proposal, inputs, now)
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

    @property
    def command_timeout_s(self) -> float | None:
        """The robot's own stop after a silence (``Robot.command_timeout_s``); None: it has none."""
        return getattr(self._robot, "command_timeout_s", None)

    def start_watchdog(
        self,
        clock: Callable[[], float],
        period_s: float | None = None,
        estop_requested: Callable[[], bool] | None = None,
    ) -> None:
        """Guard against ``drive`` not being called for ``stale_after_s`` of wall time, every
        ``period_s`` (default ``ramp_period_s``).

        ``clock`` must be the clock whose readings ``drive`` gets as ``now``: the watchdog's
        own safety ticks must continue that timeline. ``estop_requested``, polled every period
        on the watchdog's thread, says whether the traveller asked for the e-stop (it must be
        safe to call from this thread): the e-stop never waits for the main loop's tick.
        """
        if self._watchdog is not None:
            return
        period = self.safety.config.ramp_period_s if period_s is None else period_s
        self._watchdog = threading.Thread(
            target=self._watch,
            args=(clock, period, estop_requested),
            name="guidenav-safety-watchdog",
            daemon=True,
        )
        self._watchdog.start()

    def _step_dt(self, now_mono: float, period_s: float) -> float:
        """The real time since the last command sent, at most ``safety.max_dt_s``."""
        sent = [t for t in (self._last_drive_at, self._last_sent_at) if t is not None]
        elapsed = now_mono - max(sent) if sent else period_s
        return min(max(elapsed, 0.0), self.safety.config.max_dt_s)

    def _watch(
        self, clock: Callable[[], float], period_s: float, estop_requested: Callable[[], bool] | None
    ) -> None:
        failures = 0
        while not self._halt.wait(period_s):
            try:
                if estop_requested is not None and estop_requested() and not self.safety.estopped:
                    self.estop()
                self._watch_once(clock, period_s)
                failures = 0
            except Exception:  # a robot link that raises must not take the stop path with it
                failures += 1
                if failures & (failures - 1) == 0:  # the 1st, 2nd, 4th, 8th ... in a row
                    log.exception("the safety watchdog's tick failed (%d in a row); it goes on", failures)

    def _watch_once(self, clock: Callable[[], float], period_s: float) -> None:
        with self._lock:
            if self._closed or self._last_drive_at is None:
                return
            now_mono = time.monotonic()
            if now_mono - self._last_drive_at <= self.safety.config.stale_after_s:
                return
            decision = self.safety.watch(clock(), self._step_dt(now_mono, period_s))
            self._pending_events.extend(decision.events)
            self._last_sent_at = now_mono
            self._robot.send(decision.command)

    def estop(self) -> None:
        """Latch the e-stop and command zero now, without waiting for the next tick."""
        with self._lock:
            self.safety.estop()
            if not self._closed:
                self._robot.stop()

    def close(self) -> None:
        """Ramp the robot to rest by the speed profile, send the final stop, then release it.
        Safe to call more than once."""
        self._halt.set()
        with self._lock:
            if self._closed:
                return
            self._closed = True  # from here on only this ramp sends
        atexit.unregister(self._atexit)
        if self._watchdog is not None and self._watchdog is not threading.current_thread():
            self._watchdog.join(timeout=1.0)
        try:
            self._ramp_to_rest()
        except Exception:  # the robot link may already be gone; the final stop is still tried
            log.exception("ramping %s to rest failed", self.robot_name)
        try:
            self._robot.stop()
        except Exception:  # the robot link may already be gone; closing must still happen
            log.exception("sending the final stop to %s failed", self.robot_name)
        finally:
            self._robot.close()

    def _ramp_to_rest(self) -> None:
        """Commands every ``ramp_period_s`` down to zero by the speed profile, bounded by the time
        that takes from the top speed (plus a margin for a late thread)."""
        cfg, profile = self.safety.config, self.safety.profile
        stop_s = profiled_stop_s(cfg.v_max, min(profile.decel_max, cfg.decel_v), profile.jerk)
        bound = max(stop_s, cfg.w_max / cfg.decel_w) + RAMP_MARGIN_S
        deadline = time.monotonic() + bound
        while True:
            last = self.safety.last_command
            if last.v == 0.0 and last.w == 0.0:
                return
            now_mono = time.monotonic()
            with self._lock:
                command = self.safety.ramp_down(self._step_dt(now_mono, cfg.ramp_period_s), "closing")
                self._last_sent_at = now_mono
                self._robot.send(command)
            if now_mono >= deadline:
                return
            time.sleep(cfg.ramp_period_s)
