"""The target keyframe tracked in the robot's odometry frame: visual poses fused with odometry.

Why: a two-view pose gets the yaw right to a degree or two but its translation direction can
swing by tens of degrees from one frame to the next, worst where the keyframe is close and
straight ahead (forward motion has little parallax) and on the corner entry, where one bad
frame turns the robot early, its view then resembles keyframes further round, and the
localizer follows it there. The keyframe does not move, and wheel odometry knows to a few
centimetres where the robot went over the last metres, so the keyframe is held as a fixed
point in the odometry frame: a Kalman filter on its position (and a scalar one on its
heading), each visual pose a measurement with its error mostly *across* the line of sight,
an estimate far from the track (chi-square gate) set aside, and a run of rejections taken
to mean the track is the wrong one and restarted from the measurement.

When the target moves on to another keyframe, the track moves with it by the taught
odometry between the two, so a new target starts from where the old one put it rather
than from a single frame. Without odometry, or with a unit-length translation, there is
nothing to fuse with and the visual pose passes through unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from guidenav.errors import GuideNavError
from guidenav.geometry import compose, relative_odometry, wrap_angle
from guidenav.types import Odometry, Pose2D, PoseEstimate, RoutePosition, ScaleSource


@dataclass(frozen=True)
class TargetTrackerConfig:
    enabled: bool = True  # False: each frame's visual pose is used as it is, with no track
    bearing_sigma_rad: float = 0.17  # ~10 deg: a visual pose's error across the line of sight
    range_sigma_frac: float = 0.3  # its error along the line of sight, a share of the range (scale is a hint)
    min_sigma_m: float = 0.05  # floor of both
    yaw_sigma_rad: float = 0.05  # ~3 deg: a visual pose's yaw error
    # Floors of the track's own uncertainty. Consecutive views of one keyframe share their error
    # (nearly the same image pair), so they do not average out; a track allowed to shrink below
    # that error ignored a lateral offset of 0.4 m that every view reported, in the simulator.
    track_sigma_m: float = 0.2
    track_yaw_sigma_rad: float = 0.035  # ~2 deg
    drift_per_m: float = 0.05  # the odometry frame drifts against the world by this std per metre driven
    yaw_drift_per_m: float = 0.02  # rad per metre driven
    transfer_sigma_frac: float = 0.1  # taught odometry error between two keyframes, share of their gap
    gate_chi2: float = 9.21  # 2-dof 99 %: a position innovation beyond this is set aside
    yaw_gate_rad: float = 0.35  # ~20 deg: so is a yaw this far from the track
    max_rejections: int = 3  # more than this many set aside in a row: the track is wrong, restart
    # A (re)started track gives the localizer a route position only after this many views agreed with
    # it. In the simulator four views in a row had the step's sign flipped (keyframe "behind"), the
    # track restarted from them, and its route position then pushed the belief 3 m ahead.
    confirm_views: int = 4  # the view it started from included
    # A confirmed track carries the robot this far on odometry alone when no view gives a pose (a
    # turn on the spot looking where the keyframe does not, a passing van). Reporting "no pose"
    # instead made the safety layer stop the robot where the view stayed useless: it stood there.
    coast_m: float = 1.5

    def __post_init__(self) -> None:
        positive = ("bearing_sigma_rad", "range_sigma_frac", "min_sigma_m", "yaw_sigma_rad", "gate_chi2",
                    "yaw_gate_rad", "track_sigma_m", "track_yaw_sigma_rad")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise GuideNavError(f"tracker.{name} must be a positive number, got {value}")
        for name in ("drift_per_m", "yaw_drift_per_m", "transfer_sigma_frac", "coast_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise GuideNavError(f"tracker.{name} must be >= 0, got {value}")
        if self.max_rejections < 0 or self.confirm_views < 0:
            raise GuideNavError("tracker.max_rejections and tracker.confirm_views must be >= 0")


@dataclass
class _Track:
    target: int
    mean: np.ndarray  # (2,) keyframe position in the odometry frame
    cov: np.ndarray  # (2, 2)
    yaw: float  # keyframe heading in the odometry frame
    yaw_var: float
    odometry: Odometry  # robot odometry at the last update
    rejections: int = 0  # views set aside in a row
    confirmations: int = 0  # views accepted since the track (re)started
    coasted_m: float = 0.0  # driven since the last accepted view


class TargetTracker:
    """One track at a time: the keyframe the controller steers to."""

    def __init__(self, config: TargetTrackerConfig | None = None,
                 keyframe_odometry: tuple[Odometry, ...] | None = None) -> None:
        self.config = config or TargetTrackerConfig()
        self.keyframe_odometry = keyframe_odometry
        self._track: _Track | None = None

    def reset(self) -> None:
        self._track = None

    def route_position(self, distances_m: np.ndarray) -> RoutePosition | None:
        """The robot's distance along the route by the track: the target's, less how far short of it.

        This is the metric localisation the place recogniser cannot give in a corner, where keyframes
        0.2 m apart differ mostly in heading and a view turned a little early resembles one further
        round; fed back to the localizer it holds the belief to where the robot is.
        """
        track = self._track
        if track is None or not 0 <= track.target < len(distances_m):
            return None
        if track.confirmations < self.config.confirm_views or track.rejections > 0:
            return None
        here = track.odometry
        robot = relative_odometry(Odometry(float(track.mean[0]), float(track.mean[1]), track.yaw), here)
        sigma = math.sqrt(max(float(np.max(np.linalg.eigvalsh(track.cov))), 0.0)) + self.config.min_sigma_m
        return RoutePosition(float(distances_m[track.target]) + robot.x, sigma)

    def update(self, estimate: PoseEstimate, target: int | None, odometry: Odometry | None) -> PoseEstimate:
        """The target's pose in the robot frame now: ``estimate`` fused with the track."""
        if (
            not self.config.enabled
            or target is None
            or odometry is None
            or not all(math.isfinite(v) for v in (odometry.x, odometry.y, odometry.yaw))
            or (estimate.valid and estimate.scale_source == ScaleSource.UNIT)
        ):
            self._track = None
            return estimate
        track = self._predict(target, odometry)
        if not estimate.valid or estimate.pose is None:
            if track is None or track.confirmations < self.config.confirm_views:
                return estimate
            if track.coasted_m > self.config.coast_m:
                return estimate  # too far on odometry alone: the safety layer counts it and stops
            return self._output(track, estimate, f"coasting on odometry ({estimate.reason or 'no pose'})")
        pose = estimate.pose
        rotation_only = pose.x == 0.0 and pose.y == 0.0
        if track is None:
            if rotation_only:
                return estimate
            self._track = self._start(target, pose, odometry)
            return estimate
        note = self._correct(track, pose, odometry, rotation_only)
        reason = f"{estimate.reason}; {note}" if estimate.reason else note
        return self._output(self._track, estimate, reason)

    def _output(self, track: _Track, estimate: PoseEstimate, reason: str) -> PoseEstimate:
        """The track as a pose in the current robot frame."""
        here = track.odometry
        fused = relative_odometry(here, Odometry(float(track.mean[0]), float(track.mean[1]), track.yaw))
        source = estimate.scale_source if estimate.valid and estimate.scale_source != ScaleSource.UNIT \
            else ScaleSource.ODOMETRY
        if estimate.valid and estimate.pose is not None and estimate.pose.x == 0.0 and estimate.pose.y == 0.0:
            source = ScaleSource.ODOMETRY  # rotation only: the translation is the track's
        return PoseEstimate(True, fused, source, estimate.inliers, estimate.matches, reason)

    def _predict(self, target: int, odometry: Odometry) -> _Track | None:
        """The track moved to ``odometry`` (drift) and to ``target`` (taught odometry); None: none."""
        track, c = self._track, self.config
        if track is None:
            return None
        driven = math.hypot(odometry.x - track.odometry.x, odometry.y - track.odometry.y)
        track.coasted_m += driven
        track.cov = _floored(track.cov + np.eye(2) * (c.drift_per_m * driven) ** 2, c.track_sigma_m**2)
        track.yaw_var = max(track.yaw_var + (c.yaw_drift_per_m * driven) ** 2, c.track_yaw_sigma_rad**2)
        track.odometry = odometry
        if target != track.target:
            kf = self.keyframe_odometry
            if kf is None or not (0 <= target < len(kf) and 0 <= track.target < len(kf)):
                self._track = None
                return None
            step = relative_odometry(kf[track.target], kf[target])
            here = Pose2D(float(track.mean[0]), float(track.mean[1]), track.yaw)
            moved = compose(here, step)
            gap = math.hypot(step.x, step.y)
            # The heading's uncertainty swings the new point sideways by gap * sigma_yaw.
            spread = (c.transfer_sigma_frac * gap) ** 2 + track.yaw_var * gap**2
            track.mean = np.array([moved.x, moved.y])
            track.cov = track.cov + np.eye(2) * spread
            track.yaw = moved.yaw
            track.yaw_var += (c.transfer_sigma_frac * abs(step.yaw)) ** 2
            track.target = target
        return track

    def _measurement(self, pose: Pose2D, odometry: Odometry) -> tuple[np.ndarray, np.ndarray, float]:
        """(position, covariance, heading) of a visual pose, in the odometry frame."""
        c = self.config
        point = compose(Pose2D(odometry.x, odometry.y, odometry.yaw), pose)
        rho = math.hypot(pose.x, pose.y)
        along = max(c.min_sigma_m, c.range_sigma_frac * rho)
        across = max(c.min_sigma_m, c.bearing_sigma_rad * rho)
        sight = odometry.yaw + math.atan2(pose.y, pose.x)
        axes = np.array([[math.cos(sight), -math.sin(sight)], [math.sin(sight), math.cos(sight)]])
        cov = axes @ np.diag([along**2, across**2]) @ axes.T
        return np.array([point.x, point.y]), cov, point.yaw

    def _start(self, target: int, pose: Pose2D, odometry: Odometry) -> _Track:
        mean, cov, yaw = self._measurement(pose, odometry)
        return _Track(target, mean, cov, yaw, self.config.yaw_sigma_rad**2, odometry, confirmations=1)

    def _correct(self, track: _Track, pose: Pose2D, odometry: Odometry, rotation_only: bool) -> str:
        """Fold one visual pose into the track; says what became of it."""
        c = self.config
        mean, cov, yaw = self._measurement(pose, odometry)
        yaw_error = wrap_angle(yaw - track.yaw)
        outlier = abs(yaw_error) > c.yaw_gate_rad + 3.0 * math.sqrt(track.yaw_var)
        innovation = mean - track.mean
        total_cov = track.cov + cov
        if not rotation_only:
            d2 = float(innovation @ np.linalg.solve(total_cov, innovation))
            outlier = outlier or not math.isfinite(d2) or d2 > c.gate_chi2
        if outlier:
            track.rejections += 1
            if track.rejections > c.max_rejections and not rotation_only:
                self._track = self._start(track.target, pose, odometry)
                return "track restarted from the view"
            return f"view set aside ({track.rejections} in a row)"
        track.rejections = 0
        track.confirmations += 1
        track.coasted_m = 0.0
        if not rotation_only:
            gain = track.cov @ np.linalg.inv(total_cov)
            track.mean = track.mean + gain @ innovation
            track.cov = (np.eye(2) - gain) @ track.cov
        k = track.yaw_var / (track.yaw_var + c.yaw_sigma_rad**2)
        track.yaw = wrap_angle(track.yaw + k * yaw_error)
        track.yaw_var = (1.0 - k) * track.yaw_var
        return "tracked"


def _floored(cov: np.ndarray, floor: float) -> np.ndarray:
    """``cov`` with no eigenvalue below ``floor``."""
    values, vectors = np.linalg.eigh(0.5 * (cov + cov.T))
    return (vectors * np.maximum(values, floor)) @ vectors.T
