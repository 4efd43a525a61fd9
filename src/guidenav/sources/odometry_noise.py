"""The covariance that a recorded ``nav_msgs/Odometry`` carries: dead reckoning's, propagated.

A bag's odometry with all-zero covariance tells a fusion node (robot_localization, a pose
graph) that the pose is exact, and it then ignores every other sensor. Odometry only knows its
own error model, so the writer propagates one along the recorded motion:

- a distance scale error (``scale_std``), constant over the run: a legged base's is a few per
  cent, and it is what makes position error grow with distance rather than its square root;
- white jitter on each step's distance (``step_scale_std``) and heading (``yaw_step_std_rad_per_m``);
- a yaw-rate bias (``yaw_rate_bias_std_radps``), constant over the run, which bends the path.

The state is (x, y, yaw, scale error, yaw-rate bias) in the odom frame, propagated with the
Jacobian of each recorded step, as an EKF's prediction does. The unobserved axes of a planar
base (z, roll, pitch) get ``UNOBSERVED_VARIANCE``, the usual "do not use" value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from guidenav.config import check_ranges, setting
from guidenav.geometry import relative_odometry
from guidenav.types import Odometry

UNOBSERVED_VARIANCE = 1e6
_STILL_SPEED_STD_MPS = 0.01  # a twist differentiated from poses is not exactly zero either


@dataclass(frozen=True)
class DeadReckoningNoise:
    scale_std: float = setting(0.03, ge=0)  # distance scale error over the run, a fraction
    step_scale_std: float = setting(0.02, ge=0)  # white jitter of each step's distance, a fraction
    yaw_step_std_rad_per_m: float = setting(0.005, ge=0)  # white heading jitter per metre moved
    yaw_rate_bias_std_radps: float = setting(0.005, ge=0)  # yaw-rate bias over the run

    def __post_init__(self) -> None:
        check_ranges(self, "odometry noise")


class DeadReckoningCovariance:
    """Covariance of one odometry stream, stepped with each new pose."""

    def __init__(self, noise: DeadReckoningNoise | None = None) -> None:
        self.noise = noise or DeadReckoningNoise()
        self._p = np.zeros((5, 5))
        self._p[3, 3] = self.noise.scale_std**2
        self._p[4, 4] = self.noise.yaw_rate_bias_std_radps**2

    def step(self, previous: Odometry, current: Odometry, dt_s: float) -> None:
        """Propagate over the motion from ``previous`` to ``current`` (both in the odom frame)."""
        local = relative_odometry(previous, current)
        distance = math.hypot(local.x, local.y)
        direction = previous.yaw + math.atan2(local.y, local.x) if distance > 0 else previous.yaw
        c, s = math.cos(direction), math.sin(direction)
        jacobian = np.eye(5)
        jacobian[0, 2], jacobian[1, 2] = -distance * s, distance * c  # heading error swings the step
        jacobian[0, 3], jacobian[1, 3] = distance * c, distance * s  # scale error stretches it
        jacobian[2, 4] = max(dt_s, 0.0)  # yaw-rate bias turns the heading with time
        n = self.noise
        g = np.array([[c, 0.0], [s, 0.0], [0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
        white = np.diag([(n.step_scale_std * distance) ** 2, (n.yaw_step_std_rad_per_m * distance) ** 2])
        self._p = jacobian @ self._p @ jacobian.T + g @ white @ g.T

    def pose_covariance(self) -> np.ndarray:
        """The 6x6 row-major pose covariance (x, y, z, roll, pitch, yaw) of ``nav_msgs/Odometry``."""
        out = np.zeros((6, 6))
        planar = [0, 1, 5]
        out[np.ix_(planar, planar)] = self._p[:3, :3]
        for axis in (2, 3, 4):
            out[axis, axis] = UNOBSERVED_VARIANCE
        return out.ravel()

    def twist_covariance(self, vx_mps: float, vy_mps: float) -> np.ndarray:
        """The 6x6 twist covariance (child frame) of a twist moving at (``vx_mps``, ``vy_mps``)."""
        n = self.noise
        speed_var = n.scale_std**2 + n.step_scale_std**2
        speed = math.hypot(vx_mps, vy_mps)
        out = np.zeros((6, 6))
        out[0, 0] = speed_var * vx_mps**2 + _STILL_SPEED_STD_MPS**2
        out[1, 1] = speed_var * vy_mps**2 + _STILL_SPEED_STD_MPS**2
        out[5, 5] = n.yaw_rate_bias_std_radps**2 + (n.yaw_step_std_rad_per_m * speed) ** 2
        for axis in (2, 3, 4):
            out[axis, axis] = UNOBSERVED_VARIANCE
        return out.ravel()
