"""Route-frame following, for a route with a metric taught path: the path follower
(``control.path_follower``) on the fine estimate, whose state the belief takes."""

from __future__ import annotations

import dataclasses

from guidenav.control.path_follower import PathFollower
from guidenav.geometry import relative_odometry
from guidenav.localization.fine.route_frame import RouteFrameState
from guidenav.repeat.arrival import PathArrival
from guidenav.repeat.config import PipelineConfig
from guidenav.repeat.localize import FineFix
from guidenav.repeat.parts import RouteContext
from guidenav.repeat.start_creep import StartCreep
from guidenav.repeat.steer import Steered, SteerInput, no_pose, turn_ahead_by_keyframes
from guidenav.types import Belief, Command, LocalizerState, PoseEstimate, ScaleSource

POSITION_FIXES = ("pnp", "two_view")  # the route frame's measurements that have inliers


class RouteFollowing:
    def __init__(self, follower: PathFollower, route: RouteContext, config: PipelineConfig) -> None:
        self.follower = follower
        self.route = route
        self.config = config
        self.arrival = PathArrival(config.arrival_fix_within_m, config.arrival_min_walked_share)
        self.creep = StartCreep(config.start_creep_m)

    def steer(self, step: SteerInput) -> Steered:
        fix = step.fix
        assert fix is not None  # the localize step has a fine stage wherever there is a path
        self.arrival.walk.moved(step.motion.x if step.motion is not None else None)
        localization, follower = fix.localization, self.follower
        route = localization.route
        tracking = localization.state is LocalizerState.TRACKING and route is not None
        if tracking and route is not None:
            self.arrival.walk.tracked_at(route.projection.along_m)
        else:
            self.arrival.walk.lost_track()
        goal = tracking and self.arrival.arrived(route, follower, step.sent)  # type: ignore[arg-type]
        combined = dataclasses.replace(step.belief, state=localization.state, goal_reached=goal)
        creep = not tracking and self.creep.allows(localization)
        self.creep.saw(tracking)
        if not (tracking or creep):
            follower.reset()
            reason = "lost" if localization.state is LocalizerState.LOST else "localizing"
            pose, proposal, target = no_pose(reason), Command.stop(reason), None
        else:
            assert route is not None
            held = creep or route.held_by_heading
            stop_at = step.stop_point(route.projection.along_m if tracking else None)
            along = route.projection.along_m
            proposal = follower.command(
                route.pose, along, step.dt, held=held, stop_at_m=stop_at, sent_v=step.sent.v
            )
            # The subgoal keyframe as the estimate places it, for telemetry and the simulator's checks.
            steered = follower.last_target
            assert steered is not None  # command() just set it
            target = follower.path.nearest_keyframe(steered.along_m)
            seen = relative_odometry(route.pose, follower.path.pose(target))
            # valid, so no reason (the fix is the telemetry's route_fix); the inliers are those of
            # the position fix that corrected the route frame on this frame, 0 where none did
            measured = fix.measurement
            fixed = measured is not None and route.measurement in POSITION_FIXES
            inliers = measured.inliers if measured is not None and fixed else 0
            pose = PoseEstimate(True, seen, ScaleSource.ODOMETRY, inliers=inliers)
            combined = dataclasses.replace(combined, subgoal=target)
        return Steered(combined, pose, proposal, fix.estimated, target, self._yaw_ahead(fix, combined))

    def _yaw_ahead(self, fix: FineFix, belief: Belief) -> float:
        """The path's heading change ahead of the estimate; the taught turns from the subgoal
        while there is none."""
        route: RouteFrameState | None = fix.route
        if route is not None:
            return self.follower.path.heading_change(route.projection.along_m, self.config.turn_lookahead_m)
        angles, ahead = self.route.turn_angles_rad, self.config.turn_lookahead_keyframes
        return turn_ahead_by_keyframes(angles, belief, ahead)

    def release(self) -> None:
        self.follower.reset()

    def reset(self) -> None:
        self.follower.reset()
        self.arrival.reset()
        self.creep.reset()
