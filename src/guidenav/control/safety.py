"""The safety layer: the only way a command reaches a robot.

Every command passes ``SafetyLayer.apply`` and only ``SafeDriver`` calls ``Robot.send``; the
repeat pipeline, the live loop and the simulator hold a ``SafeDriver``, never a bare robot.
The layer enforces, in this order of precedence:

- e-stop: latched until ``reset_estop()``; the output is zero at once (stopping now is the
  point, the robot's own deceleration does the rest);
- non-finite input anywhere (command, clock): treated as a stop, never passed on;
- path blocked close (``control.path_blocked``: an obstacle in the walking corridor nearer than
  an emergency stop needs) -> the emergency deceleration, the one stop besides the e-stop that
  may brake harder than the speed profile;
- stale frames: no fresh frame for ``stale_after_s`` (judged by the capture stamp where the
  source has a trustworthy one, ``SensorChecks.captured_at``) -> stop;
- the source's own sensors failing (``SensorChecks``): stale odometry from a source that supplies
  odometry, a frame without depth where ``safety.path.mode=depth`` needs it (fail closed: no
  obstacle check is no go), the traveller's heartbeat gone -> stop;
- LOST localizer -> stop, reported once per episode;
- goal reached -> stop, latched (the route is done);
- path blocked further off -> never faster, braked onto it by the follower; held until the
  corridor has been clear for a while;
- paused by the traveller -> stop;
- N invalid pose estimates in a row -> speed scaled down linearly, zero at N;
- velocity clamp (one factor for v and w, so the arc is kept), scaled down smoothly when the
  live loop's ticks run long (``expect_ticks``: slower, never sawing).

Every "stop" above, and every command but the e-stop's and the close obstacle's, goes through
the one speed profile (``speed_profile.profiled_step``): within the deceleration ``decel_max``
and the ``jerk`` of ``SpeedProfileConfig``, so a stop is felt through the harness as a guide
dog's slowing, whatever its cause. A command that is smooth already passes unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from guidenav.config import check_ranges, setting
from guidenav.control.path_blocked import PathBlockedConfig, PathMonitor
from guidenav.control.robot_gate import RobotGateConfig
from guidenav.control.smoothing import RateLimits, limit_rate, scale_to_limits
from guidenav.control.speed_profile import SpeedProfileConfig, profiled_command
from guidenav.errors import GuideNavError
from guidenav.types import Command, LocalizerState


@dataclass(frozen=True)
class SafetyConfig:
    """Hard limits. They bound the controller's output whatever the controller is told.

    ``stop_decel_*`` is the emergency deceleration of the one stop that may exceed the speed
    profile besides the e-stop: an obstacle in the corridor too close for any other (0.8 m/s to
    zero in 0.2 s). Every other stop (stale camera, LOST, paused, arrived, ...) brakes by the
    speed profile (``SpeedProfileConfig.decel_max`` and ``jerk``); ``decel_*`` bound the rest.
    """

    v_max: float = setting(0.8, gt=0, le=1.5)  # m/s; 1.5 is a brisk walk: a guide never runs
    # m/s; a guide robot never backs into its traveller: 0 unless allow_reverse, and even then a shuffle
    v_reverse_max: float = setting(0.0, ge=0, le=0.3)
    allow_reverse: bool = False  # a base that must back out of a dead end, with no one behind it
    w_max: float = setting(0.8, gt=0, le=1.5)  # rad/s; ~86 deg/s, more swings the harness
    accel_v: float = setting(0.5, gt=0, le=3)  # m/s^2; more is a tug on the harness
    decel_v: float = setting(1.0, gt=0, le=3)  # m/s^2
    accel_w: float = setting(1.5, gt=0, le=4)  # rad/s^2
    decel_w: float = setting(2.0, gt=0, le=4)  # rad/s^2
    stop_decel_v: float = setting(4.0, gt=0, le=6)  # m/s^2; ~0.6 g, what a base brakes without sliding
    stop_decel_w: float = setting(6.0, gt=0, le=10)  # rad/s^2
    stale_after_s: float = setting(0.3, gt=0, le=1)  # longer, the robot walks on blind
    invalid_poses_to_stop: int = setting(5, ge=1, le=50)  # 0.5 s of bad estimates at 10 Hz
    # a longer gap between ticks is treated as this long (no big jumps)
    max_dt_s: float = setting(0.3, gt=0, le=2)
    # The watchdog's and close()'s ramp to zero send a command this often (s): each step is the
    # emergency deceleration over the real time since the previous command (SafeDriver)
    ramp_period_s: float = setting(0.02, gt=0, le=0.1)
    nominal_dt_s: float = setting(0.1, ge=0.01, le=2)  # a tick of a 0.5-100 Hz loop
    path: PathBlockedConfig = field(default_factory=PathBlockedConfig)  # the path-blocked stop
    # holding zero while the robot's own state says it may not move (control.robot_gate)
    robot_state: RobotGateConfig = field(default_factory=RobotGateConfig)

    def __post_init__(self) -> None:
        check_ranges(self, "safety")
        if self.stop_decel_v < self.decel_v or self.stop_decel_w < self.decel_w:
            raise GuideNavError("safety.stop_decel_* must be at least the comfortable decel_*")
        if self.v_reverse_max > 0 and not self.allow_reverse:
            raise GuideNavError(
                f"safety.v_reverse_max={self.v_reverse_max} backs the robot into its traveller; "
                "it must be 0 unless safety.allow_reverse=true"
            )

    def emergency_limits(self) -> RateLimits:
        return RateLimits(self.accel_v, self.stop_decel_v, self.accel_w, self.stop_decel_w)


@dataclass(frozen=True)
class SensorChecks:
    """What the live loop knows of a frame beyond its image, from what its source declared
    (``guidenav.sources.SourceBase``). Every field's default checks nothing: the simulator and
    the benchmarks, whose frames are made in-process, pass none."""

    captured_at: float | None = None  # capture time on the ``now`` clock; None: the arrival (``now``)
    odometry_fresh: bool | None = None  # the frame carries fresh odometry; None: its source supplies none
    depth_present: bool | None = None  # the frame carries depth; None: nothing needs it (mode is not depth)
    deadman: bool = False  # the traveller's heartbeat has stopped coming


@dataclass(frozen=True)
class SafetyInputs:
    """What the safety layer needs to know about this tick besides the proposed command."""

    fresh_frame: bool = False
    localizer_state: LocalizerState | None = None
    goal_reached: bool = False
    pose_valid: bool = True
    paused: bool = False
    obstacle_m: float | None = None  # nearest obstacle in the walking corridor (inf: clear; None: unknown)
    sensors: SensorChecks = field(default_factory=SensorChecks)


@dataclass(frozen=True)
class SafetyDecision:
    """The command actually sent, why, and the events that started this tick.

    Event kinds: ``estop``, ``nonfinite``, ``stale``, ``stale_odometry``, ``no_depth``,
    ``deadman``, ``lost``, ``arrived``, ``invalid_pose``, ``path_blocked`` (and ``path_clear``
    when that one ends), ``slow_loop`` (ticks running long: the speed is scaled down).
    (``paused`` and ``no_frame_yet`` stop the robot too but are not reported.)
    Each is reported once when its condition starts, not on every tick it holds.
    """

    command: Command
    events: tuple[str, ...] = ()
    stopping: bool = False  # a stop condition holds (the command is zero or on its way there)


# Conditions that stop the robot but are not news: the traveller paused it themselves, or the
# camera has not delivered its first frame yet (announcing "camera stopped" at start is wrong).
_QUIET = ("paused", "no_frame_yet")
# The stops that may brake harder than the speed profile (the command reasons they send): the
# e-stop (zero at once) and an obstacle too close for the profile (the emergency deceleration).
EMERGENCY_STOPS = ("estop", "obstacle")
# Stops through the speed profile, most urgent first (the first that holds names the command):
# the robot cannot see, cannot tell where it is, cannot know its path or its traveller is safe;
# then the route done, a run of bad poses, the traveller's pause.
BLIND_STOPS = ("nonfinite", "no_frame_yet", "stale", "stale_odometry", "no_depth", "deadman", "lost")
PROFILED_STOPS = BLIND_STOPS + ("arrived", "invalid_pose", "paused")
# The long-tick slowdown: the smoothed tick interval follows each new one by this share, so one
# slow tick slows the robot a little and a run of them a lot, without jumping.
TICK_SMOOTHING = 0.3
# ``slow_loop`` is said once the speed cap is below this share, and may be said again only after
# it has come back to this one (no announcement for the jitter of a sleep)
SLOW_ANNOUNCE_BELOW = 0.75
SLOW_CLEARED_AT = 0.95
SLOW_ZERO_SHARE = 0.85  # the speed cap is 0 from this share of the way from the tick period to stale_after_s
TICK_JITTER = 0.1  # a tick this share late is the scheduler's jitter, not load: no slowdown for it


def _finite_command(cmd: Command | None) -> bool:
    return cmd is not None and math.isfinite(cmd.v) and math.isfinite(cmd.w)


class SafetyLayer:
    """Filters proposed commands. Deterministic given (proposal, inputs, now) sequences."""

    def __init__(self, config: SafetyConfig | None = None, profile: SpeedProfileConfig | None = None) -> None:
        self.config = config or SafetyConfig()
        self.profile = profile or SpeedProfileConfig()  # the limits every stop but two keeps
        self._last = Command.stop("start")
        self._last_a = 0.0  # the acceleration of the last command (m/s^2), which the jerk limit needs
        self._last_now: float | None = None
        self._last_frame_at: float | None = None
        self._invalid_run = 0
        self._estop = False
        self._arrived = False
        self._active: set[str] = set()
        self.path = PathMonitor(self.config.path)
        self._obstacle_m = math.inf  # the latest obstacle distance in the corridor
        self._odometry_checked = False  # a frame said whether its odometry is fresh (SensorChecks)
        self._last_odometry_at: float | None = None
        self._depth_missing = False  # the latest frame lacked the depth the path check needs
        self._tick_period_s: float | None = None  # the live loop's intended tick (expect_ticks)
        self._tick_dt_s: float | None = None  # its smoothed actual tick interval
        self._last_tick_dt_s: float | None = None  # and the last one
        self._last_tick_at: float | None = None
        self._slow = False
        self._stall_unsaid = False  # the watchdog stopped a stall not yet said (_decide)

    @property
    def last_command(self) -> Command:
        return self._last

    @property
    def estopped(self) -> bool:
        return self._estop

    @property
    def last_acceleration(self) -> float:
        return self._last_a

    def seed_last_command(self, cmd: Command, accel: float = 0.0) -> None:
        """Make ``cmd`` (at ``accel``) the command the next ramp starts from: zero while the robot
        is held by its own state, its measured velocity when it may move again
        (``control.robot_gate``). A non-finite ``cmd`` seeds zero."""
        finite = _finite_command(cmd) and math.isfinite(accel)
        self._last = cmd if finite else Command.stop(cmd.reason)
        self._last_a = accel if finite else 0.0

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

    def expect_ticks(self, period_s: float) -> None:
        """The live loop ticks every ``period_s``: ticks that run longer scale the speed down
        (``load_scale``). Callers on simulated time (the simulator, benchmarks) never call it."""
        self._tick_period_s = period_s

    def load_scale(self) -> float:
        """The speed cap's share under load: 1 while ticks keep their period, then the period
        over the smoothed tick interval (the distance driven on one tick's view stays the same),
        tapering to 0 short of ``stale_after_s`` (``SLOW_ZERO_SHARE`` of the way there, so the
        jitter of ticks about as long as the watchdog's limit never lifts the speed off zero),
        where the watchdog would stop the robot anyway. Continuous, so a slow loop drives slowly
        instead of sawing between the watchdog's stop and a speed. Ticks up to ``TICK_JITTER``
        late are jitter, not load; a single tick as long as the zero point holds the cap at zero
        at once (the watchdog stepped in on it: no tick after it may speed up again)."""
        nominal, d = self._tick_period_s, self._tick_dt_s
        if nominal is None or d is None:
            return 1.0
        allowed = nominal * (1.0 + TICK_JITTER)
        zero_at = allowed + SLOW_ZERO_SHARE * (self.config.stale_after_s - allowed)
        if d >= zero_at or (self._last_tick_dt_s is not None and self._last_tick_dt_s >= zero_at):
            return 0.0
        if d <= allowed:
            return 1.0
        middle = 0.5 * (allowed + zero_at)
        taper = 1.0 if d <= middle else (zero_at - d) / (zero_at - middle)
        return (allowed / d) * taper

    def _track_ticks(self, now: float) -> None:
        period = self._tick_period_s
        if period is None or not math.isfinite(now):
            return
        last, self._last_tick_at = self._last_tick_at, now
        if last is None:
            return
        d = now - last
        # A tick much shorter than the period follows one whose clock the watchdog overtook (its
        # ``now`` was moved on to the watchdog's): its length went to that one, and it is skipped.
        if d >= 0.5 * period:
            prev = self._tick_dt_s if self._tick_dt_s is not None else period
            self._tick_dt_s = prev + TICK_SMOOTHING * (d - prev)
            self._last_tick_dt_s = d

    def _dt(self, now: float, max_dt: float | None = None) -> float:
        cfg = self.config
        cap = cfg.max_dt_s if max_dt is None else min(max_dt, cfg.max_dt_s)
        if self._last_now is None:
            return min(cfg.nominal_dt_s, cap)
        dt = now - self._last_now
        if not math.isfinite(dt):
            return min(cfg.nominal_dt_s, cap)
        # a tick that began before the watchdog's last command (the watchdog ran during it) is
        # sent right after that command: it may change nothing, not a nominal tick's worth
        return min(max(dt, 0.0), cap)

    def _conditions(self, proposal: Command | None, inputs: SafetyInputs, now: float) -> list[str]:
        """Stop conditions holding now, most urgent first; updates the frame clock and counters."""
        cfg = self.config
        held = []
        if self._estop:
            held.append("estop")
        if not math.isfinite(now) or (proposal is not None and not _finite_command(proposal)):
            held.append("nonfinite")
        sensors = inputs.sensors
        if inputs.fresh_frame and math.isfinite(now):
            captured = sensors.captured_at
            at = now if captured is None or not math.isfinite(captured) else min(captured, now)
            # a frame captured before the newest one seen (a late delivery) does not make it fresher
            self._last_frame_at = at if self._last_frame_at is None else max(self._last_frame_at, at)
            if sensors.odometry_fresh is not None:
                self._odometry_checked = True
                if sensors.odometry_fresh:
                    self._last_odometry_at = at
            if sensors.depth_present is not None:
                self._depth_missing = not sensors.depth_present
        if self._last_frame_at is None:
            held.append("no_frame_yet")
        elif not math.isfinite(now) or now - self._last_frame_at > cfg.stale_after_s:
            held.append("stale")
        if self._odometry_checked and (
            self._last_odometry_at is None
            or not math.isfinite(now)
            or now - self._last_odometry_at > cfg.stale_after_s
        ):
            held.append("stale_odometry")
        if self._depth_missing:
            held.append("no_depth")
        if sensors.deadman:
            held.append("deadman")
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
        """The command to send now, on one tick of the caller's loop.

        ``proposal`` None means "nothing new from the controller" (no fresh frame this tick):
        the last command is held, because a camera a little slower than the control rate
        must not make the robot brake and start on alternate ticks; the stale-frame watchdog
        bounds how long a command can be held.
        """
        if math.isfinite(now) and self._last_now is not None and now < self._last_now:
            # a tick whose ``now`` was taken before a stall the watchdog already ticked through:
            # its frame is as old as the stall, nothing may change faster for it, and the tick
            # counts as long as it really was
            now = self._last_now
        self._track_ticks(now)
        return self._decide(proposal, inputs, now, None)

    def watch(self, now: float, max_dt: float) -> SafetyDecision:
        """The watchdog's tick (no frame, no proposal): each change is bounded by ``max_dt`` of
        the deceleration, its own period, so the first command after a stall is no step."""
        return self._decide(None, SafetyInputs(fresh_frame=False), now, max_dt)

    def ramp_down(self, dt: float, reason: str) -> Command:
        """One step of the speed profile's stop over ``dt`` (``SafeDriver.close``, the robot gate)."""
        return self._profiled(Command.stop(reason), dt)

    def _profiled(self, target: Command, dt: float) -> Command:
        """The next command towards ``target`` by the speed profile; it becomes the last command."""
        cfg, p = self.config, self.profile
        limits = RateLimits(cfg.accel_v, min(p.decel_max, cfg.decel_v), cfg.accel_w, cfg.decel_w)
        self._last, self._last_a = profiled_command(self._last, self._last_a, target, dt, limits, p.jerk)
        return self._last

    def _emergency(self, reason: str, dt: float) -> Command:
        """The emergency deceleration to zero: the close obstacle's alone (``EMERGENCY_STOPS``)."""
        last = self._last
        self._last = limit_rate(last, Command.stop(reason), dt, self.config.emergency_limits())
        self._last_a = (self._last.v - last.v) / dt if dt > 0 else 0.0
        return self._last

    def _decide(
        self, proposal: Command | None, inputs: SafetyInputs, now: float, max_dt: float | None
    ) -> SafetyDecision:
        cfg = self.config
        held = self._conditions(proposal, inputs, now)
        dt = self._dt(now, max_dt) if math.isfinite(now) else min(cfg.nominal_dt_s, max_dt or math.inf)
        if math.isfinite(now):
            self._last_now = now
        events = tuple(k for k in held if k not in self._active and k not in _QUIET)
        if "path_blocked" in self._active and "path_blocked" not in held:
            events += ("path_clear",)
        self._active = set(held)
        scale = self.load_scale()
        if not self._slow and scale < SLOW_ANNOUNCE_BELOW:
            self._slow, events = True, events + ("slow_loop",)
        elif self._slow and scale >= SLOW_CLEARED_AT:
            self._slow = False
        if max_dt is not None and "stale" in events:
            # the watchdog's stale stop is said with the loop's next tick, once it is known whether
            # the loop came back slow: then the stop was the slowness's, said as slow_loop (else a
            # loop with ticks just over stale_after_s would say "camera problem" every tick)
            self._stall_unsaid, events = True, tuple(e for e in events if e != "stale")
        elif max_dt is None and self._stall_unsaid:
            self._stall_unsaid = False
            if not self._slow and "stale" not in events:
                events += ("stale",)

        if "estop" in held:
            self.seed_last_command(Command.stop("estop"))
            return SafetyDecision(self._last, events, True)
        if "path_blocked" in held and self._close_obstacle():  # before the other stops: none masks it
            return SafetyDecision(self._emergency("obstacle", dt), events, True)
        stop = next((k for k in PROFILED_STOPS if k in held), None)
        if stop is None and "path_blocked" in held:
            return SafetyDecision(self._profiled(self._blocked(proposal), dt), events, True)
        if stop is not None:
            return SafetyDecision(self._profiled(Command.stop(stop), dt), events, True)
        if proposal is None:  # no new frame this tick: keep going until the watchdog says otherwise
            last = self._last
            if scale < 1.0 and abs(last.v) > cfg.v_max * scale:  # but slower where ticks run long
                self._profiled(Command(last.v * scale, last.w * scale, f"{last.reason}; slow loop"), dt)
            elif self._last_a != 0.0:  # braking: on along the profile; speeding up: eased off
                on = max(0.0, last.v + min(self._last_a, 0.0) * dt)
                self._profiled(Command(on, last.w, last.reason), dt)
            return SafetyDecision(self._last, events, False)

        v_max = cfg.v_max * scale
        v = min(max(proposal.v, -cfg.v_reverse_max * scale), v_max)
        w = proposal.w
        if v != proposal.v and proposal.v != 0.0:  # keep the arc when v was clipped
            w = proposal.w * v / proposal.v
        v, w = scale_to_limits(v, w, max(cfg.v_max, cfg.v_reverse_max) * scale, cfg.w_max * scale)
        reason = proposal.reason if scale >= 1.0 else f"{proposal.reason}; slow loop x{scale:.2f}"
        if self._invalid_run > 0:
            scale = 1.0 - self._invalid_run / cfg.invalid_poses_to_stop
            v, w = v * scale, w * scale
            reason = f"{reason}; slowing: {self._invalid_run} invalid poses"
        return SafetyDecision(self._profiled(Command(v, w, reason), dt), events, False)

    def _close_obstacle(self) -> bool:
        """Something in the corridor closer than an emergency stop from this speed needs."""
        cfg = self.config
        return self._obstacle_m <= cfg.path.hard_stop_distance(self._last.v, cfg.stop_decel_v)

    def _blocked(self, proposal: Command | None) -> Command:
        """The path is blocked: never faster than now, nor than the braking curve onto the
        obstacle's standoff allows, so the robot slows even where no follower brakes for it (the
        paper's subgoal steering, the start creep); the follower's own braking is followed where
        it comes sooner. A tick without a new proposal holds the speed as it stands. The speed
        wanted, which the speed profile then brakes to."""
        cfg = self.config
        if proposal is None:
            return self._last
        if not _finite_command(proposal):
            return Command.stop("path_blocked")
        room = self._obstacle_m - cfg.path.standoff_m
        cap = math.sqrt(2.0 * cfg.path.decel * max(0.0, room)) if math.isfinite(room) else math.inf
        v = max(0.0, min(proposal.v, self._last.v, cap))
        w = proposal.w * v / proposal.v if proposal.v > 1e-6 else 0.0
        return Command(v, w, "path_blocked")
