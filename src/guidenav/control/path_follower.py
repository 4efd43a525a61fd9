"""Steering along the taught path from the route-frame estimate (pure pursuit, or the paper's law).

The estimate places the robot on the taught path; the follower takes the path point
``lookahead`` further along, expressed in the robot's frame, and drives the arc through it
(pure pursuit: curvature 2 y / L^2). The lookahead grows with speed, so the robot does not
weave at walking pace and does not cut a corner by more than the lookahead allows. It slows
before turns (the heading change of the path within ``turn_window_m``, and the curvature it
would have to drive), before a stop point and before the end of the route. With the speed
profile on (the default, ``control.speed_profile``) the slowing is planned from the path's
turns and the stop points ahead and executed within deceleration and jerk limits; off, the speed
steps down when a turn comes within ``turn_window_m``, braked at the acceleration limits
(``control.smoothing``).

``law = "polar"`` steers with the paper's polar law (``control.controller``) at the same path
point instead, posed with the path's heading there: the ablation of the steering law alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from guidenav.config import check_ranges, setting
from guidenav.control.controller import ControlContext, Controller, ControllerConfig, ramp
from guidenav.control.smoothing import limit_axis, limit_rate, scale_to_limits
from guidenav.control.speed_profile import (
    SpeedGovernor,
    SpeedLimit,
    SpeedProfileConfig,
    allowed_speed,
    path_speed_caps,
)
from guidenav.geometry import relative_odometry
from guidenav.localization.fine.taught_path import TaughtPath
from guidenav.types import Command, Pose2D, PoseEstimate, ScaleSource

LAWS = ("pursuit", "polar")


@dataclass(frozen=True)
class PathFollowerConfig:
    law: str = setting("pursuit", choices=LAWS)
    lookahead_m: float = setting(0.8, gt=0, le=20)  # at standstill ...
    lookahead_per_speed_s: float = setting(0.8, ge=0, le=10)  # ... plus this many seconds of travel
    # heading change of the path this far ahead slows the robot
    turn_window_m: float = setting(3.0, ge=0, le=50)
    # a path point further off than ~57 deg: turn before driving
    turn_on_spot_rad: float = setting(1.0, ge=0, le=math.pi)
    # the route is done when the robot is this close to its end
    goal_tolerance_m: float = setting(0.3, ge=0, le=10)
    goal_slow_radius_m: float = setting(1.5, ge=0, le=20)  # slow down over the last metres of the route
    # While the estimate is held on heading fixes alone (no position fix for a while), drive at
    # this fraction of the speed limit: an along-track error from the odometry costs less at a
    # turn, and each metre is seen on more frames for the next position fix.
    held_speed_scale: float = setting(0.5, gt=0, le=1)

    def __post_init__(self) -> None:
        check_ranges(self, "follower")


@dataclass(frozen=True)
class FollowTarget:
    """The path point steered at, in the robot frame, and where it lies along the path."""

    point: Pose2D
    along_m: float
    remaining_m: float  # path left to the route's end from the robot's place


class PathFollower:
    """Speed and yaw-rate limits, turn slow-down and the polar law come from ``ControllerConfig``."""

    def __init__(
        self,
        path: TaughtPath,
        config: PathFollowerConfig | None = None,
        limits: ControllerConfig | None = None,
        speed: SpeedProfileConfig | None = None,
    ) -> None:
        self.path = path
        self.config = config or PathFollowerConfig()
        self.limits = limits or ControllerConfig()
        self.speed = speed or SpeedProfileConfig()
        self.governor = SpeedGovernor(self.speed)
        self._polar = Controller(self.limits)
        self._last = Command.stop("start")
        self.last_target: FollowTarget | None = None
        self._cap_along, self._caps = self._turn_caps()

    def reset(self) -> None:
        self._polar.reset()
        self._last = Command.stop("reset")
        self.governor.reset()
        self.last_target = None

    def _turn_caps(self) -> tuple[np.ndarray, np.ndarray]:
        """The path's speed cap every ``speed.cap_step_m``: from its heading change over
        ``turn_window_m`` centred there (once per route: the path does not change)."""
        k, window = self.limits, self.config.turn_window_m
        along = np.arange(0.0, self.path.length_m + 1e-9, self.speed.cap_step_m)
        turn = [self.path.heading_change(s - 0.5 * window, window) for s in along]
        caps = path_speed_caps(
            turn, k.v_max, k.turn_slowdown_start_rad, k.turn_slowdown_full_rad, k.turn_min_speed_scale
        )
        return along, caps

    def speed_limits(self, along_m: float, stop_at_m: float | None) -> list[SpeedLimit]:
        """What the speed profile must meet ahead: the turn caps below the speed limit, the
        stop point, the route's end."""
        c = self.speed
        ahead = (self._cap_along > along_m) & (self._cap_along <= along_m + c.horizon_m)
        ahead &= self._caps < self.limits.v_max
        at, caps = self._cap_along[ahead], self._caps[ahead]
        limits = [SpeedLimit(float(s - along_m), float(v)) for s, v in zip(at, caps, strict=True)]
        # the route's end: planned to stand halfway into the goal tolerance, so that the robot is
        # nearly still when it is done
        limits.append(SpeedLimit(self.path.length_m - 0.5 * self.config.goal_tolerance_m - along_m, 0.0))
        if stop_at_m is not None:
            limits.append(SpeedLimit(stop_at_m - along_m, 0.0))
        return limits

    def target(self, pose: Pose2D, along_m: float) -> FollowTarget:
        c = self.config
        lookahead = c.lookahead_m + c.lookahead_per_speed_s * max(0.0, self._last.v)
        end = self.path.length_m
        s = min(along_m + lookahead, end)
        point = self.path.point_at(s)
        return FollowTarget(relative_odometry(pose, point), s, max(0.0, end - along_m))

    def done(self, along_m: float) -> bool:
        return along_m >= self.path.length_m - self.config.goal_tolerance_m

    def command(
        self,
        pose: Pose2D,
        along_m: float,
        dt_s: float | None,
        held: bool = False,
        stop_at_m: float | None = None,
        sent_v: float | None = None,
    ) -> Command:
        """The next (v, w): the law at the path point, slowed for turns, the stop point and the
        end, rate-limited.

        ``held``: the estimate has no recent position fix (``RouteFrameState.held_by_heading``).
        ``stop_at_m``: a stop point ahead (a curb, an on-command turn; ``traveller.stops``).
        ``sent_v``: the speed the robot was last sent, where another hand (the safety layer)
        may have changed it: the speed profile continues from there."""
        c, k = self.config, self.limits
        dt = dt_s if dt_s is not None and math.isfinite(dt_s) and dt_s > 0 else k.nominal_dt_s
        dt = min(dt, 3.0 * k.nominal_dt_s)
        goal = self.target(pose, along_m)
        self.last_target = goal  # what this command steered at (telemetry, the subgoal shown)
        if sent_v is not None and math.isfinite(sent_v) and abs(sent_v - self.governor.v) > 0.05:
            self.governor.reset(sent_v)
        if self.done(along_m) and self.speed.enabled:  # brake onto the end within the profile's limits
            v = self.governor.speed(0.0, self.speed_limits(along_m, stop_at_m), dt)
            self._last = Command(v, limit_axis(self._last.w, 0.0, k.accel_w, k.decel_w, dt), "arrived")
            return self._last
        if self.done(along_m):
            self._last = limit_rate(self._last, Command.stop("arrived"), dt, k.rate_limits())
            return self._last
        if self.speed.enabled:
            return self._profiled(goal, along_m, dt, held, stop_at_m)
        turn_ahead = self.path.max_turn_ahead(along_m, c.turn_window_m)
        if c.law == "polar":
            estimate = PoseEstimate(True, goal.point, ScaleSource.ODOMETRY)
            yaw_ahead = self.path.heading_change(goal.along_m, c.turn_window_m)
            wanted = self._polar.target(
                estimate, ControlContext(dt_s=dt, yaw_ahead_rad=yaw_ahead, metric=True)
            )
        else:
            wanted = self._pursuit(goal, turn_ahead)
        v = wanted.v
        if goal.remaining_m < c.goal_slow_radius_m:  # brake smoothly onto the route's end
            v = min(v, k.v_max * max(0.25, goal.remaining_m / c.goal_slow_radius_m))
        if held:
            v = min(v, k.v_max * c.held_speed_scale)
        if stop_at_m is not None:  # without the profile: the braking curve of the deceleration limit
            v = min(v, math.sqrt(2.0 * k.decel_v * max(0.0, stop_at_m - along_m)))
        v, w = scale_to_limits(v, wanted.w, k.v_max, k.w_max)
        self._last = limit_rate(self._last, Command(v, w, wanted.reason), dt, k.rate_limits())
        return self._last

    def _profiled(
        self, goal: FollowTarget, along_m: float, dt: float, held: bool, stop_at_m: float | None
    ) -> Command:
        """The law's steering at the speed the profile allows: the arc kept, the yaw rate limited."""
        c, k = self.config, self.limits
        if c.law == "polar":
            estimate = PoseEstimate(True, goal.point, ScaleSource.ODOMETRY)
            wanted = self._polar.target(estimate, ControlContext(dt_s=dt, metric=True))
        else:
            wanted = self._pursuit(goal, 0.0)
        v_wanted = min(wanted.v, k.v_max * c.held_speed_scale) if held else wanted.v
        limits = self.speed_limits(along_m, stop_at_m)
        v = self.governor.speed(v_wanted, limits, dt)
        w = wanted.w * v / wanted.v if wanted.v > 1e-6 else wanted.w
        w = max(-k.w_max, min(k.w_max, w))
        w = limit_axis(self._last.w, w, k.accel_w, k.decel_w, dt)  # the speed is smooth already
        self._last = Command(v, w, wanted.reason + self._slowed_for(limits, v_wanted, stop_at_m is not None))
        return self._last

    def _slowed_for(self, limits: list[SpeedLimit], v_wanted: float, stop_point: bool) -> str:
        """The tag of what the profile slows for ("" while the law's own speed holds), for the
        telemetry's ``cmd_reason``: a turn's cap, the stop point (last of ``limits`` when there
        is one) or the route's end."""
        plan = (self.speed.plan_decel, self.speed.jerk)
        if allowed_speed(limits, *plan)[0] >= v_wanted:
            return ""
        binding = min(limits, key=lambda limit: allowed_speed([limit], *plan)[0])
        if binding.speed_m_s > 0.0:
            return "+turn"
        return "+stop_ahead" if stop_point and binding is limits[-1] else "+route_end"

    def _pursuit(self, goal: FollowTarget, turn_ahead: float) -> Command:
        c, k = self.config, self.limits
        x, y = goal.point.x, goal.point.y
        reach = math.hypot(x, y)
        bearing = math.atan2(y, x) if reach > 1e-6 else 0.0
        if abs(bearing) > c.turn_on_spot_rad:  # facing away from the path: turn first
            return Command(0.0, math.copysign(k.w_max * 0.6, bearing), "turn_to_path")
        curvature = 2.0 * y / max(reach * reach, 1e-6)
        v = k.v_max * ramp(
            turn_ahead, k.turn_slowdown_start_rad, k.turn_slowdown_full_rad, k.turn_min_speed_scale
        )
        v *= ramp(abs(bearing), 0.3, c.turn_on_spot_rad, 0.3)
        if abs(curvature) > 1e-6:  # the arc must be drivable within the yaw-rate limit
            v = min(v, k.w_max / abs(curvature))
        tags = "pursuit" + ("+turn_ahead" if turn_ahead > k.turn_slowdown_start_rad else "")
        return Command(v, v * curvature, tags)
