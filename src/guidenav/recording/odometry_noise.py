"""The covariance that a recorded ``nav_msgs/Odometry`` carries: dead reckoning's, propagated.

A bag's odometry with all-zero covariance tells a fusion node (robot_localization, a pose
graph) that the pose is exact, and it then ignores every other sensor. Odometry only knows its
own error model, so the writer propagates one along the recorded motion. The model is the
simulator's (``sim/robot.py``, handed over by ``sim.trainer.odometry_noise``), which is also the
default for a real base. Every error is one per metre driven or per radian turned, as a wheeled
or legged base's dead reckoning has: a base standing still gathers none, whatever the time.

- a distance scale bias, constant over the run (a base's scale is off by a few per cent), which
  makes the error grow with the distance rather than its square root;
- a heading bias per metre, constant over the run (uneven wheels or legs turn the base);
- a heading error per radian turned, a random walk in the angle (its variance grows with the
  angle turned, whichever way);
- a distance scale error and a heading error per metre that wander (first-order Gauss-Markov
  over time, with a stationary std and a time constant), so they neither average out nor stay
  constant;
- white jitter on each step's distance and heading.

The state is (x, y, yaw, scale bias, scale drift, heading bias, heading drift), propagated with
each recorded step's Jacobian of the unicycle model, as an EKF's prediction does: a step of
length ``d`` turning by ``dyaw`` moves the heading error by ``d`` times the heading errors per
metre and adds ``|dyaw|`` times the turn noise's variance, and it moves the position error by
``d`` times the scale errors along the step and ``d`` times the heading error across it. The
heading variance therefore never falls; the position's may, where the robot comes back (a
heading or scale error made on the way out is undone on the way back, as the Monte Carlo
spread of the same errors shows: ``eval.odometry_spread``). The unobserved axes
of a planar base (z, roll, pitch) get ``UNOBSERVED_VARIANCE``, the usual "do not use" value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from guidenav.config import check_ranges, setting
from guidenav.geometry import relative_odometry, wrap_angle
from guidenav.types import Pose2D

UNOBSERVED_VARIANCE = 1e6
_STILL_SPEED_STD_MPS = 0.01  # a twist differentiated from poses is not exactly zero either
_STILL_RATE_STD_RADPS = 0.01  # nor is its yaw rate


@dataclass(frozen=True)
class DeadReckoningNoise:
    scale_bias_std: float = setting(0.017, ge=0, le=0.5)  # constant over the run (uniform +-3 %: 0.03/sqrt 3)
    scale_drift_std: float = setting(0.01, ge=0, le=0.5)  # wandering scale error, stationary std (fraction)
    turn_std_per_sqrt_rad: float = setting(0.02, ge=0, le=1)  # heading error per sqrt(radian turned)
    yaw_bias_std_rad_per_m: float = setting(0.0023, ge=0, le=1)  # heading per metre, constant (+-0.004)
    yaw_drift_std_rad_per_m: float = setting(0.002, ge=0, le=1)  # wandering heading error per metre
    drift_tau_s: float = setting(15.0, gt=0, le=3600)  # time constant of both wandering errors
    step_scale_std: float = setting(0.02, ge=0, le=0.5)  # white jitter of each step's distance, a fraction
    yaw_step_std_rad_per_m: float = setting(0.005, ge=0, le=1)  # white heading jitter per metre moved

    def __post_init__(self) -> None:
        check_ranges(self, "odometry noise")


# state: x, y, yaw, scale bias, scale drift, heading bias per m, heading drift per m
_X, _Y, _YAW, _BIAS, _DRIFT, _HEADING_BIAS, _HEADING = range(7)


# Heading uniformly unknown: the variance of an angle uniform on (-pi, pi].
_UNKNOWN_HEADING_VARIANCE = math.pi**2 / 3.0


def _bounded(planar: np.ndarray, travelled_m: float) -> np.ndarray:
    """The linearised (x, y, yaw) covariance, held to what is physically possible.

    Once the heading error nears a radian the linearisation overstates everything: it gives a
    heading variance beyond a uniform angle's and a position spread beyond the distance driven.
    Each axis is capped there (a heading that is unknown; an end point anywhere on the circle of
    the distance travelled, per-axis variance d^2/2) by scaling its row and column, which keeps
    the matrix positive semi-definite.
    """
    caps = np.array([travelled_m**2 / 2.0, travelled_m**2 / 2.0, _UNKNOWN_HEADING_VARIANCE])
    variances = np.diag(planar)
    scale = np.ones(3)
    over = variances > caps
    scale[over] = np.sqrt(caps[over] / variances[over])
    return planar * np.outer(scale, scale)


def _row_major_6x6(planar: np.ndarray) -> np.ndarray:
    """A planar (x, y, yaw) covariance as ROS's 6x6 (x, y, z, roll, pitch, yaw), flattened; the
    axes a planar base does not observe get ``UNOBSERVED_VARIANCE``."""
    out = np.diag([0.0, 0.0, UNOBSERVED_VARIANCE, UNOBSERVED_VARIANCE, UNOBSERVED_VARIANCE, 0.0])
    axes = [0, 1, 5]
    out[np.ix_(axes, axes)] = planar
    return out.ravel()


class DeadReckoningCovariance:
    """Covariance of one odometry stream, stepped with each new pose."""

    def __init__(self, noise: DeadReckoningNoise | None = None) -> None:
        self.noise = noise or DeadReckoningNoise()
        n = self.noise
        self._travelled_m = 0.0
        stds = [0.0, 0.0, 0.0, n.scale_bias_std, n.scale_drift_std]
        self._p = np.diag(np.square([*stds, n.yaw_bias_std_rad_per_m, n.yaw_drift_std_rad_per_m]))

    def step(self, previous: Pose2D, current: Pose2D, dt_s: float) -> None:
        """Propagate over the motion from ``previous`` to ``current`` (both in the odom frame)."""
        n = self.noise
        dt_s = max(dt_s, 0.0)
        local = relative_odometry(previous, current)
        distance = math.hypot(local.x, local.y)
        self._travelled_m += distance
        direction = previous.yaw + math.atan2(local.y, local.x) if distance > 0 else previous.yaw
        c, s = math.cos(direction), math.sin(direction)
        decay = math.exp(-dt_s / n.drift_tau_s)
        f = np.eye(7)
        f[_X, _YAW], f[_Y, _YAW] = -distance * s, distance * c  # heading error swings the step
        for scale in (_BIAS, _DRIFT):  # scale errors stretch it
            f[_X, scale], f[_Y, scale] = distance * c, distance * s
        f[_YAW, _HEADING_BIAS] = f[_YAW, _HEADING] = distance  # heading errors per metre driven
        f[_DRIFT, _DRIFT] = f[_HEADING, _HEADING] = decay
        q = np.zeros((7, 7))
        step_var = (n.step_scale_std * distance) ** 2
        q[:2, :2] = step_var * np.array([[c * c, c * s], [c * s, s * s]])
        turned = abs(wrap_angle(current.yaw - previous.yaw))
        q[_YAW, _YAW] = (n.yaw_step_std_rad_per_m * distance) ** 2 + n.turn_std_per_sqrt_rad**2 * turned
        q[_DRIFT, _DRIFT] = n.scale_drift_std**2 * (1.0 - decay**2)
        q[_HEADING, _HEADING] = n.yaw_drift_std_rad_per_m**2 * (1.0 - decay**2)
        self._p = f @ self._p @ f.T + q

    def pose_covariance(self) -> np.ndarray:
        """The 6x6 row-major pose covariance (x, y, z, roll, pitch, yaw) of ``nav_msgs/Odometry``."""
        return _row_major_6x6(_bounded(self._p[:3, :3], self._travelled_m))

    def twist_covariance(self, vx_mps: float, vy_mps: float) -> np.ndarray:
        """The 6x6 twist covariance (child frame) of a twist moving at (``vx_mps``, ``vy_mps``)."""
        n = self.noise
        speed_var = n.scale_bias_std**2 + n.scale_drift_std**2 + n.step_scale_std**2
        speed = math.hypot(vx_mps, vy_mps)
        heading_var = n.yaw_bias_std_rad_per_m**2 + n.yaw_drift_std_rad_per_m**2 + n.yaw_step_std_rad_per_m**2
        return _row_major_6x6(
            np.diag(
                [
                    speed_var * vx_mps**2 + _STILL_SPEED_STD_MPS**2,
                    speed_var * vy_mps**2 + _STILL_SPEED_STD_MPS**2,
                    heading_var * speed**2 + _STILL_RATE_STD_RADPS**2,
                ]
            )
        )
