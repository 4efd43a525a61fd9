"""The one per-frame code path of repeat, run as a script of steps:
perceive -> localize (coarse, then fine) -> steer -> stops and safety -> announce.

``RepeatPipeline.step(frame, now)`` is called by the live loop, the benchmark and the
simulator alike, so what is measured is what drives the robot. The pipeline holds a
``SafeDriver``, never a bare robot: every command it produces has passed the safety layer
and has been sent by the time ``step`` returns.

On a route with a metric taught path (teach odometry, and the keyframes' 3D points where
teach built them), the stages are: the global descriptor and the Bayes filter (coarse: which
keyframe), the route-frame estimator corrected by PnP against the keyframes' points (fine:
along-track, lateral, heading; ``localization.fine.fine_localizer``), and the path follower on the
taught path (``repeat.route_following``). A route with neither odometry nor structure has no
metric path: there the paper's way remains, the relative pose of the subgoal keyframe steered
at by the polar law (``repeat.subgoal_steering``).

Each step owns its state; the pipeline keeps only the clock and the latest fresh frame's
answer, which a tick without a frame repeats.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from guidenav.control.controller import Controller
from guidenav.control.path_blocked import PathCheck
from guidenav.control.safe_driver import SafeDriver
from guidenav.control.safety import SensorChecks
from guidenav.localization.fine.route_frame import RouteFrameState
from guidenav.localization.fine.route_measurement import MeasurementReport
from guidenav.repeat.announce import Announce, AnnounceInput
from guidenav.repeat.config import PipelineConfig
from guidenav.repeat.localize import Localize
from guidenav.repeat.parts import DescriptorStage, LocalizerStage, PoseStage, RouteContext, RouteNavigation
from guidenav.repeat.perceive import Perceive, PerceiveInput
from guidenav.repeat.result import STAGES, StepResult
from guidenav.repeat.route_following import RouteFollowing
from guidenav.repeat.steer import Steered, Steering, SteerInput
from guidenav.repeat.stops_and_safety import SafetyInput, StopsAndSafety
from guidenav.repeat.subgoal_steering import SubgoalSteering
from guidenav.traveller.cues import LandmarkCues
from guidenav.traveller.stops import LandmarkStops
from guidenav.types import Frame


@dataclass(frozen=True)
class _Fresh:
    """The latest fresh frame's answer."""

    index: int | None
    steered: Steered
    route: RouteFrameState | None
    measurement: MeasurementReport | None
    obstacle_m: float | None


class RepeatPipeline:
    def __init__(
        self,
        descriptor: DescriptorStage,
        localizer: LocalizerStage,
        pose_estimator: PoseStage,
        controller: Controller,
        driver: SafeDriver,
        route: RouteContext,
        config: PipelineConfig | None = None,
        navigation: RouteNavigation | None = None,
        cues: LandmarkCues | None = None,
        stops: LandmarkStops | None = None,
        path_check: PathCheck | None = None,
        keyframe_images: Sequence[np.ndarray] = (),
    ) -> None:
        self.config = config = config or PipelineConfig()
        self.route = route
        self.navigation = navigation  # None: no metric path, the paper's subgoal steering
        self.pose_estimator = pose_estimator
        self.localizer = localizer
        self.driver = driver
        self.path_check = path_check  # the path-blocked stop's obstacle distance (depth, or vision)
        self.keyframe_images = keyframe_images  # for the rerun log and the vision obstacle cue
        size, odometry = route.image_size, config.use_odometry
        self.perceive = Perceive(descriptor, size, odometry, path_check, keyframe_images)
        self.localize = Localize(localizer, navigation)
        self.steering: Steering = (
            SubgoalSteering(pose_estimator, controller, route, config)
            if navigation is None
            else RouteFollowing(navigation.follower, route, config)
        )
        self.stops_and_safety = StopsAndSafety(driver, stops, path_check)
        self.announce = Announce(config.announce_turn_rad, config.turn_lookahead_m, cues)
        self._last_now: float | None = None
        self._fresh: _Fresh | None = None

    def prepare(self, image: np.ndarray) -> np.ndarray:
        """A live frame as the stages see it (``Perceive.prepare``)."""
        return self.perceive.prepare(image)

    def step(
        self, frame: Frame | None, now: float, paused: bool = False, sensors: SensorChecks | None = None
    ) -> StepResult:
        """Process ``frame`` (None: no fresh frame this tick) and send one command through safety.

        ``paused``: the traveller holds the robot; perception still runs, so the belief stays
        current and resuming does not start from a stale position. ``sensors``: what the live
        loop knows of the frame's capture stamp, odometry, depth and the traveller's heartbeat.
        """
        t_start = time.perf_counter()
        timings = dict.fromkeys(STAGES, 0.0)
        dt = None if self._last_now is None else now - self._last_now
        self._last_now = now
        if frame is not None:
            self._fresh = self._perceive_localize_steer(frame, dt, now, timings)
        fresh, latest = frame is not None, self._fresh
        steered = latest.steered if latest is not None else None
        t_safety = time.perf_counter()
        driven = self.stops_and_safety.drive(
            SafetyInput(
                fresh=fresh,
                proposal=steered.proposal if fresh and steered is not None else None,
                belief=steered.belief if steered is not None else None,
                pose=steered.pose if steered is not None else None,
                estimated=fresh and steered is not None and steered.estimated,
                obstacle_m=latest.obstacle_m if fresh and latest is not None else None,
                paused=paused,
                sensors=sensors or SensorChecks(),
                now=now,
            )
        )
        t_end = time.perf_counter()
        timings["control"] += (t_end - t_safety) * 1e3  # controller + safety + send
        timings["total"] = (t_end - t_start) * 1e3
        if latest is None or steered is None:
            return StepResult(driven.command, None, None, timings, driven.events, fresh, cause=driven.cause)
        said = ()
        if fresh:
            heard = AnnounceInput(
                steered.yaw_ahead_rad, steered.belief, latest.route, driven.events, driven.stop_events
            )
            said = self.announce.run(heard)
        return StepResult(
            driven.command,
            steered.belief,
            steered.pose,
            timings,
            driven.events + said,
            fresh,
            latest.index,
            steered.yaw_ahead_rad,
            steered.target,
            latest.route,
            latest.measurement if fresh else None,
            driven.cause,
        )

    def _perceive_localize_steer(
        self, frame: Frame, dt: float | None, now: float, timings: dict[str, float]
    ) -> _Fresh:
        """The steps that run on a fresh frame, up to the proposal the safety layer gets."""
        sent = self.stops_and_safety.sent
        route = self._fresh.route if self._fresh is not None else None
        keyframe = route.keyframe if route is not None else None
        percept = self.perceive.run(PerceiveInput(frame, dt, sent, keyframe))
        t1 = time.perf_counter()
        belief = self.localize.coarse(percept)
        t2 = time.perf_counter()
        fix = self.localize.fine(percept, belief, dt)
        stops = self.stops_and_safety
        stop_point = functools.partial(stops.stop_point, obstacle_m=percept.obstacle_m, now=now)
        steer = SteerInput(percept.image, belief, fix, percept.motion, dt, sent, stop_point)
        steered = self.steering.steer(steer)
        if steered.relocalize:
            self.localize.relocalize()
        t3 = time.perf_counter()
        timings.update(descriptor=percept.descriptor_ms, localizer=(t2 - t1) * 1e3)
        timings.update(pose=(t3 - t2) * 1e3)
        route_now = fix.route if fix is not None else None
        measurement = fix.measurement if fix is not None else None
        return _Fresh(frame.index, steered, route_now, measurement, percept.obstacle_m)

    def go(self) -> bool:
        """The traveller's "go" (``StopsAndSafety.go``): True when the robot was waiting for it."""
        return self.stops_and_safety.go()

    def release_estop(self) -> None:
        """Clear an e-stop; the route-frame estimate widens, for the robot may have been carried.

        While the robot is e-stopped a person may lift or push it (an intervention: back onto
        the path), and its odometry does not see where it was carried. The estimate keeps its
        place but widens its spread, so the next views can pull it to where the robot now is.
        """
        self.stops_and_safety.release_estop()
        self.steering.release()
        self.localize.carried()

    def reset(self) -> None:
        """Start the route afresh (a new attempt): every step's per-route state."""
        self.perceive.reset()
        self.localize.reset()
        self.steering.reset()
        self.stops_and_safety.reset()
        self.announce.reset()
        self._last_now, self._fresh = None, None
