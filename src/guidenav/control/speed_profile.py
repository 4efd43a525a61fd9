"""The speed profile: slow before turns and stops within deceleration and jerk limits.

A guide dog's handler feels the dog slowing through the harness before a curve or a curb, and
that is the cue. A speed that steps down when a turn comes into view (a ramp on the heading
change ahead, braked at the acceleration limit) is felt as a tug instead: the deceleration
jumps from zero to its limit in one tick. This module plans the slowing from what lies ahead
and executes it with a bounded rate of change of acceleration (jerk).

Planning: every speed limit ahead is a constraint (distance ``d``, speed ``v_c``): the speed
caps of the taught path's turns (``path_speed_caps``, precomputed once per route) and the stop
points (a curb, an on-command turn, the route's end, with ``v_c = 0``). The speed allowed now
is the lowest braking curve over them, ``sqrt(v_c^2 + 2 a_plan d)``, the speed from which each
can still be met braking at ``a_plan``; a stop's curve ends with a deceleration that fades out
at the jerk limit (``stop_curve``), so that standing still is not a jolt either.

Execution: ``SpeedGovernor`` tracks that curve with feed-forward of the curve's own
deceleration, and changes its acceleration by at most ``jerk`` per second, so the
deceleration builds up and fades out smoothly. ``a_plan`` sits below the deceleration limit
``decel_max``, which leaves the tracker room to catch up with its jerk-limited onset.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from guidenav.config import check_ranges, setting
from guidenav.control.smoothing import RateLimits, limit_axis
from guidenav.errors import GuideNavError
from guidenav.types import Command

STOPPED_M_S = 0.02  # below this a command towards a stop is zero: no endless creeping towards it
SETTLED_M_S = 0.01  # this close to the speed wanted, the speed is the speed wanted
REST_M_S = 0.005  # a stop's last speed: from here the robot stands
# A stop's last deceleration fades out at this share of the jerk limit: at 5 Hz the fade then
# spans several ticks, and the tracker has room to follow it.
PLAN_JERK_SHARE = 0.5
FADE_PLAN_SHARE = 0.8  # ``profiled_step`` plans its fade at this share of the jerk limit


@dataclass(frozen=True)
class SpeedProfileConfig:
    # off: the speed steps down when a turn comes within ``follower.turn_window_m`` (the former profile)
    enabled: bool = True
    plan_decel: float = setting(0.3, gt=0, le=3)  # m/s^2: the braking curves are planned at this
    decel_max: float = setting(0.5, gt=0, le=3)  # m/s^2: the tracker never brakes harder (e-stops aside)
    accel: float = setting(0.4, gt=0, le=3)  # m/s^2
    jerk: float = setting(0.8, gt=0, le=10)  # m/s^3
    track_time_s: float = setting(0.4, gt=0, le=10)  # how fast a speed error is closed
    horizon_m: float = setting(10.0, gt=0, le=100)  # constraints further ahead are not looked at
    # spacing of the path's precomputed speed caps (finer: memory)
    cap_step_m: float = setting(0.25, ge=0.01, le=10)

    def __post_init__(self) -> None:
        check_ranges(self, "speed")
        if self.plan_decel > self.decel_max:
            raise GuideNavError("speed.plan_decel must not exceed speed.decel_max")


@dataclass(frozen=True)
class SpeedLimit:
    """A speed to be down to ``distance_m`` ahead (0 m/s: a stop there)."""

    distance_m: float
    speed_m_s: float


def stop_curve(distance_m: float, decel: float, jerk: float) -> tuple[float, float]:
    """(speed, deceleration) on the braking curve that stops ``distance_m`` ahead: constant
    ``decel``, and over the last ``decel^3 / (6 jerk^2)`` metres a deceleration that fades to
    zero at ``jerk`` (speed ``jerk t^2 / 2`` with ``t`` the time left), so the stop itself is
    not a jolt."""
    if distance_m <= 0.0:
        return 0.0, 0.0
    fade_m = decel**3 / (6.0 * jerk**2)
    if distance_m < fade_m:
        left_s = (6.0 * distance_m / jerk) ** (1.0 / 3.0)
        return 0.5 * jerk * left_s**2, jerk * left_s
    fade_v = decel**2 / (2.0 * jerk)
    return math.sqrt(fade_v**2 + 2.0 * decel * (distance_m - fade_m)), decel


def allowed_speed(limits: Sequence[SpeedLimit], plan_decel: float, jerk: float) -> tuple[float, float]:
    """(speed allowed now, the deceleration its curve asks for there) over ``limits``; (inf, 0)
    for none. The curve's deceleration is what the tracker feeds forward: a robot on the curve
    ``v^2 = v_c^2 + 2 a d`` slows at ``a`` exactly. A stop's curve is ``stop_curve``. A limit
    that is not a number is a stop here: nothing unknown may let the robot drive on."""
    best, decel = math.inf, 0.0
    for limit in limits:
        if not (math.isfinite(limit.distance_m) and math.isfinite(limit.speed_m_s)):
            return 0.0, 0.0
        if limit.speed_m_s == 0.0:
            speed, slowing = stop_curve(limit.distance_m, plan_decel, PLAN_JERK_SHARE * jerk)
        else:
            room = max(0.0, limit.distance_m)
            speed, slowing = math.sqrt(limit.speed_m_s**2 + 2.0 * plan_decel * room), plan_decel
        if speed < best:
            best, decel = speed, slowing
    return best, decel


def path_speed_caps(
    turn_at: Sequence[float], v_max: float, start_rad: float, full_rad: float, min_scale: float
) -> np.ndarray:
    """The speed cap at each sample of a path from the turn there (its heading change over a
    window centred on it): ``v_max`` on the straight, ``min_scale * v_max`` from ``full_rad`` on,
    linear between (the turn slow-down of ``ControllerConfig``)."""
    turn = np.abs(np.asarray(turn_at, np.float64))
    scale = np.clip((turn - start_rad) / max(full_rad - start_rad, 1e-9), 0.0, 1.0)
    return v_max * (1.0 - (1.0 - min_scale) * scale)


def profiled_step(
    v: float, a: float, target: float, dt: float, decel: float, accel: float, jerk: float
) -> tuple[float, float]:
    """(speed, acceleration) after ``dt`` on the way from (``v``, ``a``) to ``target``: the one
    speed profile that every stop and every command outside the e-stop and the emergency
    obstacle stop passes (``control.safety``).

    A target that can be met within the limits (deceleration ``decel``, acceleration ``accel``,
    ``jerk`` on the change of acceleration) is met at once: a command that is already smooth (the
    path follower's, braking onto a curb on its own curve) passes unchanged. Any other target (a
    stop, a speed that stepped down) is approached at the limits, the acceleration built up and
    faded out at ``jerk``, never more of it than the gap left can still be eased off from, so
    the robot lands on the target, and on standing still, without a jolt. The speed never
    crosses zero in one step (forward and reverse are separate motions), and a zero target is met
    only from an acceleration that one step of jerk takes away."""
    if not (math.isfinite(dt) and dt > 0):
        return v, a
    if v == 0.0 and target == 0.0:
        return 0.0, 0.0
    step = jerk * dt
    landing = (target - v) / dt
    slack = 1e-9
    # standing still is for good: a stop is landed on only from an acceleration that fades at once
    final = target == 0.0 and abs(landing) > step + slack
    if -decel - slack <= landing <= accel + slack and abs(landing - a) <= step + slack and not final:
        return target, landing
    gap = target - v
    # planned a little inside the jerk limit, so that ticks of uneven length still land on it
    ease = _fade_from(abs(gap) / dt, FADE_PLAN_SHARE * step)
    shrinking = abs(target) < abs(v) and target * v >= 0.0
    wanted = math.copysign(min(ease, decel if shrinking else accel), gap)
    new_a = min(max(wanted, a - step), a + step)
    new_v = v + new_a * dt
    if abs(new_v - target) < 1e-12:
        new_v = target
    past_zero = (new_v < 0.0 <= min(v, target)) or (new_v > 0.0 >= max(v, target))
    if past_zero:  # never through standing still
        return 0.0, -v / dt
    # past it: on it where the jerk limit allows, and always when faster than it (the target is
    # also a speed limit: a robot speeding up never overshoots it; one braking may go slower)
    over = abs(new_v) > abs(target) >= abs(v)  # past a speed it speeds up to (or holds)
    if over or ((new_v - target) * gap > 0.0 and abs(landing - a) <= step + slack):
        return target, landing
    return new_v, new_a


def _fade_from(share: float, step: float) -> float:
    """The largest acceleration ``a`` that fades to zero in steps of ``step`` while the speed
    changes by ``share`` ticks' worth of it: ``a``, ``a - step``, ... down to the last ``a - m
    step`` in [0, step) sum to ``share``, so the speed lands on the target just as the
    acceleration is one step of jerk from zero (``(m + 1) a - step m (m + 1) / 2 = share``)."""
    if not math.isfinite(share / step) or share / step > 1e12:  # a tick of no length: no limit from it
        return math.inf
    m = max(0, int(0.5 * (math.sqrt(1.0 + 8.0 * share / step) - 1.0)))
    for _ in range(4):  # the estimate of m is off by at most one either way
        a = (share + step * m * (m + 1) / 2.0) / (m + 1)
        if a < m * step and m > 0:
            m -= 1
        elif a >= (m + 1) * step:
            m += 1
        else:
            return a
    return a


def profiled_command(
    last: Command, last_a: float, target: Command, dt: float, limits: RateLimits, jerk: float
) -> tuple[Command, float]:
    """(command, its acceleration) after ``dt`` from ``last`` (at ``last_a``) towards ``target``:
    the speed by ``profiled_step`` (``limits.decel_v`` and ``accel_v``), the yaw rate on the
    target's arc at that speed (while stopping: on the arc the robot is on), within the yaw
    limits. The reason is the target's."""
    v, a = profiled_step(last.v, last_a, target.v, dt, limits.decel_v, limits.accel_v, jerk)
    if abs(target.v) > 1e-6:
        w = target.w * v / target.v
    elif target.w == 0.0 and abs(last.v) > 1e-6:
        w = last.w * v / last.v
    else:
        w = target.w
    return Command(v, limit_axis(last.w, w, limits.accel_w, limits.decel_w, dt), target.reason), a


def profiled_stop_s(v: float, decel: float, jerk: float) -> float:
    """How long ``profiled_step`` takes from ``v`` (at no acceleration) to standing still: the
    deceleration built up and faded out at ``jerk``, held at ``decel`` between where the speed
    asks for it."""
    v = abs(v)
    if v <= 0.0:
        return 0.0
    if v <= decel * decel / jerk:  # never reaches ``decel``: up and down at the jerk limit
        return 2.0 * math.sqrt(v / jerk)
    return v / decel + decel / jerk


class SpeedGovernor:
    """Speed commands that meet the limits ahead within the deceleration and jerk limits.

    Stateful in the speed and acceleration it last commanded; ``reset`` when the robot stood
    still by another hand (an e-stop, a new route)."""

    def __init__(self, config: SpeedProfileConfig | None = None) -> None:
        self.config = config or SpeedProfileConfig()
        self.v = 0.0
        self.a = 0.0

    def reset(self, speed: float = 0.0) -> None:
        self.v, self.a = max(0.0, speed), 0.0

    def speed(self, wanted: float, limits: Sequence[SpeedLimit], dt: float) -> float:
        """The speed to command for the next ``dt``: ``wanted`` (the steering's own speed) where
        nothing ahead asks for less, else the braking curve of the binding limit."""
        c = self.config
        if not math.isfinite(dt) or dt <= 0:
            return self.v
        wanted = max(0.0, wanted) if math.isfinite(wanted) else 0.0  # a speed that is no number: stop
        curve, curve_decel = allowed_speed(limits, c.plan_decel, c.jerk)
        # braking for a stop ahead (the route's end is always one): the last of it eases off
        stopping = any(limit.speed_m_s == 0.0 for limit in limits) and curve <= wanted
        if curve < wanted:
            # follow the curve: its deceleration, scaled to where the robot is on it, plus feedback
            feed = -curve_decel * (self.v / curve if curve > 1e-6 else 1.0)
            target_a = feed + (curve - self.v) / c.track_time_s
        else:
            target_a = (wanted - self.v) / c.track_time_s
        target_a = min(max(target_a, -c.decel_max), c.accel)
        step = c.jerk * dt
        a = min(max(target_a, self.a - step), self.a + step)
        if stopping and a < 0.0:
            # never brake harder than the speed left can ease off from at the jerk limit: a stop
            # that lands on zero from a full deceleration is a jolt
            floor = c.jerk * (dt - math.sqrt(dt * dt + 2.0 * self.v / c.jerk))
            a = max(a, min(floor, self.a + step))
        v = self.v + a * dt
        landing = (wanted - self.v) / dt  # the acceleration that lands on the speed wanted
        gentle = abs(landing) <= step and abs(landing - self.a) <= step
        if curve >= wanted and abs(v - wanted) < SETTLED_M_S and gentle:
            v, a = wanted, landing  # settled, within the jerk limit: no endless creeping towards it
        if v <= 0.0 or (stopping and curve <= STOPPED_M_S and v <= REST_M_S):
            v, a = 0.0, 0.0
        self.v, self.a = v, a
        return v


__all__ = [
    "SpeedGovernor",
    "SpeedLimit",
    "SpeedProfileConfig",
    "allowed_speed",
    "path_speed_caps",
    "profiled_command",
    "profiled_step",
    "profiled_stop_s",
    "stop_curve",
]
