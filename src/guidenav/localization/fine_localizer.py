"""Coarse and fine localization together: the Bayes filter says where on the route, the
route-frame estimator says where exactly, and each checks the other.

Per frame: the estimator is started from the coarse belief when it has no pose; it is moved
by the repeat odometry (or, without odometry, by the motion that was commanded); the frame's
features correct it (``RouteMeasurer``); and the two stages are compared. The answer is one
state for the safety layer:

- TRACKING: the estimator holds a position measured within ``route_frame.lost_after_m``;
- LOCALIZING: the coarse stage has not locked on yet, or the estimator awaits its first fix;
- LOST: the coarse stage is lost, the estimator went without a fix too long, or the two
  disagree. The estimator is then dropped and the coarse stage relocalises over the route.
"""

from __future__ import annotations

from dataclasses import dataclass

from guidenav.localization.route_frame import EstimatorStatus, RouteFrameEstimator, RouteFrameState
from guidenav.localization.route_measurement import MeasurementReport, RouteMeasurer
from guidenav.perception.features.base import LocalFeatures
from guidenav.types import Belief, LocalizerState, Pose2D


@dataclass(frozen=True)
class Localization:
    """The localize stage's answer for one frame."""

    state: LocalizerState
    route: RouteFrameState | None  # None while the estimator has no pose
    measurement: MeasurementReport | None


class FineLocalizer:
    def __init__(self, estimator: RouteFrameEstimator, measurer: RouteMeasurer) -> None:
        self.estimator = estimator
        self.measurer = measurer

    def reset(self) -> None:
        self.estimator.reset()

    def carried(self) -> None:
        """An e-stop was released: the robot may have been moved by hand."""
        self.estimator.carried()

    def update(
        self, belief: Belief, features: LocalFeatures, motion: Pose2D | None, dt_s: float
    ) -> Localization:
        estimator = self.estimator
        if belief.state is LocalizerState.LOST:
            estimator.reset()
            return Localization(LocalizerState.LOST, None, None)
        if estimator.status is EstimatorStatus.UNINITIALISED:
            if belief.state is not LocalizerState.TRACKING:
                return Localization(LocalizerState.LOCALIZING, None, None)
            estimator.start_at(belief.node)
        else:
            estimator.predict(motion, dt_s)
        along = estimator.path.project(estimator.pose, estimator.state_segment).along_m
        report = self.measurer.measure(features, estimator, along)
        coarse = (
            float(estimator.path.along_m[belief.node]) if belief.state is LocalizerState.TRACKING else None
        )
        estimator.check(coarse)
        route = estimator.state()
        if route.status is EstimatorStatus.LOST:
            estimator.reset()
            return Localization(LocalizerState.LOST, route, report)
        if route.status is EstimatorStatus.TRACKING:
            return Localization(LocalizerState.TRACKING, route, report)
        return Localization(LocalizerState.LOCALIZING, route, report)
