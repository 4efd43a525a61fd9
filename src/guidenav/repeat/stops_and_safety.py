"""Stops and safety: where to brake (a landmark's stop point, ``traveller.stops``, or short of an
obstacle in the corridor, ``control.path_blocked``), and the safety layer that every command
passes on its way to the robot (``control.safe_driver.SafeDriver``).

The step owns the driver, so it alone knows what was sent last; the other steps are given it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from guidenav.control.path_blocked import PathCheck
from guidenav.control.safe_driver import SafeDriver
from guidenav.control.safety import SafetyInputs, SensorChecks
from guidenav.repeat.command_cause import CommandCause
from guidenav.traveller.stops import LandmarkStops
from guidenav.types import Belief, Command, PoseEstimate


@dataclass(frozen=True)
class SafetyInput:
    fresh: bool  # a fresh frame this tick
    proposal: Command | None  # None: no fresh frame, nothing new to propose
    belief: Belief | None  # the latest frame's
    pose: PoseEstimate | None
    estimated: bool  # a pose was estimated on this tick's frame (only real failures count)
    obstacle_m: float | None  # this tick's frame's obstacle; None: not known, or no frame
    paused: bool  # the traveller holds the robot
    sensors: SensorChecks
    now: float


@dataclass(frozen=True)
class Driven:
    command: Command  # what was sent
    events: tuple[str, ...]  # the safety layer's
    stop_events: tuple[str, ...]  # the stop points' on this tick (what the robot stops for), not said yet
    cause: str  # what limited the command (``repeat.command_cause``): telemetry's cmd_reason


class StopsAndSafety:
    def __init__(
        self, driver: SafeDriver, stops: LandmarkStops | None = None, path_check: PathCheck | None = None
    ) -> None:
        self.driver = driver
        self.stops = stops  # curb / crossing (and on-command turn) stops that wait for "go"
        self.path_check = path_check
        self.sent = Command.stop("start")
        self.cause = CommandCause()
        self._stop_events: tuple[str, ...] = ()
        self._blocked_at_m: float | None = None  # the stop short of an obstacle, while the block holds

    def stop_point(self, along_m: float | None, obstacle_m: float | None, now: float) -> float | None:
        """The stop point to brake onto at ``along_m`` (None: not tracking), whichever comes first."""
        stop_at = None
        if self.stops is not None:
            update = self.stops.update(along_m, self.sent.v, now)
            self._stop_events, stop_at = self._stop_events + update.events, update.stop_at_m
        if not self.driver.safety.path.blocked or self.path_check is None:  # its verdict of the last tick
            self._blocked_at_m = None
            return stop_at
        if along_m is not None and obstacle_m is not None and math.isfinite(obstacle_m):
            # where the obstacle stands along the path, kept while the block holds: the robot stops
            # short of it, and waits there even once the person has stepped out of the corridor
            short = along_m + max(0.0, obstacle_m - self.path_check.config.standoff_m)
            blocked = self._blocked_at_m
            self._blocked_at_m = short if blocked is None else min(blocked, short)
        if self._blocked_at_m is None:
            return stop_at
        return self._blocked_at_m if stop_at is None else min(stop_at, self._blocked_at_m)

    def drive(self, step: SafetyInput) -> Driven:
        """Send the proposal (None: no fresh frame) through the safety layer to the robot."""
        belief, pose = step.belief, step.pose
        inputs = SafetyInputs(
            fresh_frame=step.fresh,
            localizer_state=belief.state if belief is not None else None,
            goal_reached=bool(belief.goal_reached) if belief is not None else False,
            pose_valid=pose.valid if step.estimated and pose is not None else True,
            # standing at a stop point for the traveller's "go": held as a pause is
            paused=step.paused or (self.stops is not None and self.stops.waiting is not None),
            obstacle_m=step.obstacle_m,
            sensors=step.sensors,
        )
        before = self.driver.safety.last_command  # the watchdog's, where it braked since the last tick
        decision = self.driver.drive(step.proposal, inputs, step.now)
        cause = self.cause.name(step.proposal, before, self.sent, decision.command, decision.stopping)
        self.sent = decision.command
        said, self._stop_events = self._stop_events, ()
        return Driven(decision.command, decision.events, said, cause)

    def go(self) -> bool:
        """The traveller's "go": the robot waiting at a curb or before a turn moves on, and a robot
        that its own state holds after a fall, lying or locked, is asked to stand and walk on
        (``SafeDriver.recover``: the Go2's BalanceStand; never without this go). True when either
        was waiting; a "go" at any other time changes nothing (``traveller.stops``)."""
        recovering = self.driver.recover()
        return (self.stops is not None and self.stops.go()) or recovering

    def release_estop(self) -> None:
        self.driver.safety.reset_estop()
        self.sent = Command.stop("estop released")

    def reset(self) -> None:
        self.driver.safety.reset_route()
        if self.stops is not None:
            self.stops.reset()
        self.sent = Command.stop("start")
        self.cause.reset()
        self._stop_events, self._blocked_at_m = (), None
