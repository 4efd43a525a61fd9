"""Coarse and fine localization together: the Bayes filter says where on the route, the
route-frame estimator says where exactly, and each checks the other.

Per frame: the estimator is started from the coarse belief when it has no pose; it is moved
by the repeat odometry (or, without odometry, by the motion that was commanded); the frame's
features correct it (``RouteMeasurer``); and the two stages are compared. The answer is one
state for the safety layer:

- TRACKING: the estimator holds a position measured within ``route_frame.lost_after_m``;
- LOCALIZING: the coarse stage has not locked on yet, or the estimator awaits its first fix;
- LOST: the coarse stage is lost, the two disagree, the estimate left the taught path
  (``route_frame.off_path_m``), the estimator went without a fix too long (measured headings
  hold it up to ``route_frame.heading_hold_m``), or a start was not confirmed by a fix within
  ``route_frame.first_fix_frames``. The robot stops, and LOST holds until the next fix. What
  follows depends on why:

  - the two disagree, the estimate is off the path, or the coarse stage is lost: nobody knows
    the place, so the estimator is dropped and the coarse stage searches the whole route
    (``relocalize``);
  - no fix over a distance, or an unconfirmed start, while the coarse stage tracks and
    agrees: the place is known to a few metres, only the fine pose is missing. The estimator
    restarts there (first where it was, then at the coarse belief) and waits for a fix, with
    the measurer's wider search. A whole-route search here threw away what both stages
    agreed on: among hundreds of look-alike keyframes in evening light it did not become
    confident again from a robot that stands. After ``route_frame.local_retries`` unconfirmed starts the
    coarse lock itself is doubted, and the whole route is searched after all.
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
    relocalize: bool = False  # LOST, and the coarse stage must search the whole route again


class FineLocalizer:
    def __init__(self, estimator: RouteFrameEstimator, measurer: RouteMeasurer) -> None:
        self.estimator = estimator
        self.measurer = measurer
        self.reset()

    def reset(self) -> None:
        self.estimator.reset()
        self._resume: RouteFrameState | None = None  # where a stale estimate restarts
        self._lost = False  # LOST since the last fix: retrying near the coarse belief
        self._retries = 0

    def carried(self) -> None:
        """An e-stop was released: the robot may have been moved by hand."""
        self.estimator.carried()
        self._resume = None

    def update(
        self, belief: Belief, features: LocalFeatures, motion: Pose2D | None, dt_s: float
    ) -> Localization:
        estimator = self.estimator
        if belief.state is LocalizerState.LOST:
            self.reset()
            return Localization(LocalizerState.LOST, None, None)
        if estimator.status is EstimatorStatus.UNINITIALISED:
            if belief.state is not LocalizerState.TRACKING:
                self._resume = None
                return Localization(self._waiting(), None, None)
            resume, self._resume = self._resume, None
            if resume is not None:
                estimator.start_from(resume.pose, resume.projection.segment)
            else:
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
            return self._lost_now(route, report, coarse)
        if route.status is EstimatorStatus.TRACKING:
            self._lost, self._retries = False, 0
            return Localization(LocalizerState.TRACKING, route, report)
        return Localization(self._waiting(), route, report)

    @property
    def lost_since_fix(self) -> bool:
        """LOST, and retrying near the coarse belief until the next fix."""
        return self._lost

    def _waiting(self) -> LocalizerState:
        return LocalizerState.LOST if self._lost else LocalizerState.LOCALIZING

    def _lost_now(
        self, route: RouteFrameState, report: MeasurementReport | None, coarse: float | None
    ) -> Localization:
        """The estimator just went LOST: retry near the coarse belief, or search the whole route."""
        estimator = self.estimator
        reason = estimator.lost_reason
        limit = estimator.config.disagreement_m
        agrees = coarse is not None and abs(route.projection.along_m - coarse) <= limit
        self._retries += int(reason == "unconfirmed")
        retry = self._retries < estimator.config.local_retries
        local = reason in ("no_fix", "unconfirmed") and agrees and retry
        estimator.reset()
        self._resume = route if local and reason == "no_fix" else None
        self._lost = local
        if not local:
            self._retries = 0
        return Localization(LocalizerState.LOST, route, report, relocalize=not local)
