"""The simulated robot: unicycle kinematics with the imperfections a real base has.

A controller that only ever meets a perfect integrator looks better than it is. This robot
executes a command only after ``latency_s``, approaches it with a first-order lag, adds
actuator noise and a yaw drift, and reports odometry that is wrong the way a real base's is.
The true pose is what the renderer and the metrics use; the controller never sees it.

Odometry errors, and why each is there. Each grows with the distance driven or the angle
turned, as a wheeled or legged base's dead reckoning does: a robot standing still gathers none.

- a **scale bias** per run, drawn once per robot within ``±odom_scale_bias_max``: a legged or
  wheeled base is off by a few per cent, and differently on the teach day and the repeat day
  (gait, load, floor), so the teach odometry and the repeat odometry disagree on what a metre is;
- a **turn noise** per radian turned (``odom_turn_noise_std``: a random walk in the angle, its
  variance proportional to the angle turned): a turn is measured a little off each time;
- **correlated noise** on the distance scale and on the heading per metre, each a first-order
  Gauss-Markov (Ornstein-Uhlenbeck) process with time constant ``odom_noise_tau_s``: slip wanders
  over seconds, so over 10 m the error does not average out as white noise drawn fresh every
  0.1 s does (2 % white noise leaves ~0.1 % over 10 m; this leaves ~its std);
- small **white jitter** per step on top (``odom_noise_frac``, ``odom_yaw_noise_std``);
- the **unobserved yaw drift** per metre (uneven wheels or legs, a camber), drawn once per robot
  within ``±yaw_drift_rad_per_m_max``, acts on the true motion only.

``trainer.odometry_noise`` hands the same model to the bag writer, whose covariance
(``recording.odometry_noise``) propagates it; ``tests/recording/test_odometry_noise.py`` checks
the two against each other.

Every robot draws its errors from its own ``seed``. The teach run (``record_teach``: route seed
+ 1) and the closed-loop repeat (``run_closed_loop``: route seed + 11) use different seeds, so
teach and repeat odometry are drawn independently. (Route k's repeat seed equals route k+10's
teach seed; that ties two different routes' robots, never a route's teach to its own repeat.)
The odometry errors come from a generator of their own, so switching them off leaves the
actuator noise, and with it the true motion, exactly as it was.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from guidenav.geometry import wrap_angle
from guidenav.types import Command, Pose2D


@dataclass(frozen=True)
class RobotConfig:
    tau_v_s: float = 0.25  # first-order lag of forward speed
    tau_w_s: float = 0.15  # first-order lag of yaw rate
    latency_s: float = 0.1  # command -> motors
    v_noise_frac: float = 0.05  # actuator noise, std as a fraction of |v|
    w_noise_std: float = 0.02  # rad/s
    # per-run heading drift of the true motion, rad per metre driven, uniform in +-this (uneven
    # wheels or legs; an uncalibrated wheeled base turns a few tenths of a degree per metre)
    yaw_drift_rad_per_m_max: float = 0.004
    footprint_radius_m: float = 0.3
    odom_scale_bias_max: float = 0.03  # per-run distance scale bias, uniform in +-this
    odom_turn_noise_std: float = 0.02  # heading error per sqrt(radian turned): ~3 degrees per full turn
    odom_scale_noise_std: float = 0.01  # correlated distance scale error, stationary std (fraction)
    odom_yaw_noise_per_m_std: float = 0.002  # correlated heading error, rad per metre, stationary std
    odom_noise_tau_s: float = 15.0  # time constant of both correlated errors
    odom_noise_frac: float = 0.02  # white distance jitter, std as a fraction of each step
    odom_yaw_noise_std: float = 0.005  # white yaw jitter, rad per metre of each step
    odometry: bool = True  # offer (noisy) odometry to the stack at all


@dataclass
class RobotState:
    x: float
    y: float
    yaw: float
    v: float = 0.0
    w: float = 0.0


class GaussMarkov:
    """First-order Gauss-Markov (Ornstein-Uhlenbeck) process with stationary std ``std``.

    Exact discretisation, so the statistics do not depend on the step length; it starts from
    the stationary distribution, so the error is there from the first metre.
    """

    def __init__(self, std: float, tau_s: float, rng: np.random.Generator) -> None:
        self.std, self.tau_s, self.rng = std, tau_s, rng
        self.value = std * float(rng.standard_normal())

    def step(self, dt: float) -> float:
        a = math.exp(-dt / self.tau_s) if self.tau_s > 0 else 0.0
        self.value = a * self.value + self.std * math.sqrt(1.0 - a * a) * float(self.rng.standard_normal())
        return self.value


class SimRobot:
    """Integrates commands into a true pose and a separately erring odometry estimate."""

    def __init__(self, config: RobotConfig, x: float, y: float, yaw: float, seed: int = 0) -> None:
        self.config = config
        self.rng = np.random.default_rng(seed)
        odom_rng = np.random.default_rng([seed, 1])  # its own stream: see the module docstring
        self._odom_rng = odom_rng
        self.odom_scale_bias = float(odom_rng.uniform(-1.0, 1.0)) * config.odom_scale_bias_max
        self._scale_err = GaussMarkov(config.odom_scale_noise_std, config.odom_noise_tau_s, odom_rng)
        self._yaw_err = GaussMarkov(config.odom_yaw_noise_per_m_std, config.odom_noise_tau_s, odom_rng)
        per_run = np.random.default_rng([seed, 2])  # the per-run drift: a stream of its own
        self.yaw_drift_rad_per_m = float(per_run.uniform(-1.0, 1.0)) * config.yaw_drift_rad_per_m_max
        self.state = RobotState(x, y, yaw)
        self._odom = Pose2D(0.0, 0.0, 0.0)
        self._pending: deque[tuple[float, Command]] = deque()
        self._active = Command(0.0, 0.0)
        self._time = 0.0

    def place(self, x: float, y: float, yaw: float) -> None:
        """Put the robot down at a new true pose, stopped (a person lifting it back onto the path).

        Odometry keeps integrating from where it was, as a real base's would.
        """
        self.state = RobotState(x, y, yaw)
        self._pending.clear()
        self._active = Command(0.0, 0.0)

    def send(self, command: Command) -> None:
        self._pending.append((self._time + self.config.latency_s, command))

    def step(self, dt: float) -> None:
        cfg, s = self.config, self.state
        while self._pending and self._pending[0][0] <= self._time + 1e-9:
            self._active = self._pending.popleft()[1]
        v_target = self._active.v * (1.0 + cfg.v_noise_frac * self.rng.standard_normal())
        w_target = self._active.w + cfg.w_noise_std * self.rng.standard_normal()
        s.v += (v_target - s.v) * (1.0 - math.exp(-dt / cfg.tau_v_s))
        s.w += (w_target - s.w) * (1.0 - math.exp(-dt / cfg.tau_w_s))
        w_true = s.w + self.yaw_drift_rad_per_m * abs(s.v)
        mid = s.yaw + 0.5 * w_true * dt
        dx, dy = s.v * dt * math.cos(mid), s.v * dt * math.sin(mid)
        s.x += dx
        s.y += dy
        s.yaw = wrap_angle(s.yaw + w_true * dt)
        self._integrate_odometry(s.v * dt, s.w * dt, dt)
        self._time += dt

    def _integrate_odometry(self, ds: float, dyaw: float, dt: float) -> None:
        """Wheel/leg odometry of the commanded-axis motion: scale biases, correlated and white
        errors, each per metre driven or per radian turned; the drift of the true motion is not seen."""
        cfg, rng = self.config, self._odom_rng
        scale = 1.0 + self.odom_scale_bias + self._scale_err.step(dt)
        ds_meas = ds * (scale + cfg.odom_noise_frac * rng.standard_normal())
        heading_per_m = self._yaw_err.step(dt) + cfg.odom_yaw_noise_std * rng.standard_normal()
        turn_error = cfg.odom_turn_noise_std * math.sqrt(abs(dyaw)) * rng.standard_normal()
        dyaw_meas = dyaw + turn_error + heading_per_m * abs(ds)
        o = self._odom
        mid = o.yaw + 0.5 * dyaw_meas
        self._odom = Pose2D(
            o.x + ds_meas * math.cos(mid), o.y + ds_meas * math.sin(mid), wrap_angle(o.yaw + dyaw_meas)
        )

    def odometry(self) -> Pose2D | None:
        return self._odom if self.config.odometry else None

    @property
    def time_s(self) -> float:
        return self._time
