"""The odometry covariance a bag carries matches the spread of the error model it describes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidenav.errors import GuideNavError
from guidenav.eval.odometry_spread import odometry_spread
from guidenav.recording.odometry_noise import UNOBSERVED_VARIANCE, DeadReckoningCovariance, DeadReckoningNoise
from guidenav.types import Pose2D

NOISE = DeadReckoningNoise(
    scale_bias_std=0.02,
    scale_drift_std=0.01,
    turn_std_per_sqrt_rad=0.03,
    yaw_bias_std_rad_per_m=0.003,
    yaw_drift_std_rad_per_m=0.005,
    drift_tau_s=5.0,
    step_scale_std=0.02,
    yaw_step_std_rad_per_m=0.01,
)
STEP_M, DT_S, TURN_RAD = 0.1, 0.1, 0.004  # 1 m/s along a gentle curve


def _nominal_path(steps: int) -> list[Pose2D]:
    poses, x, y, yaw = [Pose2D(0.0, 0.0, 0.0)], 0.0, 0.0, 0.0
    for _ in range(steps):
        x, y = x + STEP_M * math.cos(yaw), y + STEP_M * math.sin(yaw)
        yaw += TURN_RAD
        poses.append(Pose2D(x, y, yaw))
    return poses


def _monte_carlo_final(steps: int, runs: int, rng: np.random.Generator) -> np.ndarray:
    """Final (x, y, yaw) of many runs drawn from the model the propagation assumes (the wandering
    errors as exactly discretised Gauss-Markov processes, started stationary, as the simulator's)."""
    n = NOISE
    scale_bias = rng.normal(0.0, n.scale_bias_std, runs)
    heading_bias = rng.normal(0.0, n.yaw_bias_std_rad_per_m, runs)
    scale_drift = rng.normal(0.0, n.scale_drift_std, runs)
    heading_drift = rng.normal(0.0, n.yaw_drift_std_rad_per_m, runs)
    decay = math.exp(-DT_S / n.drift_tau_s)
    x, y, yaw = np.zeros(runs), np.zeros(runs), np.zeros(runs)
    for _ in range(steps):
        d = STEP_M * (1.0 + scale_bias + scale_drift + rng.normal(0.0, n.step_scale_std, runs))
        x, y = x + d * np.cos(yaw), y + d * np.sin(yaw)
        jitter = rng.normal(0.0, n.yaw_step_std_rad_per_m * STEP_M, runs)
        turn = rng.normal(0.0, n.turn_std_per_sqrt_rad * math.sqrt(TURN_RAD), runs)
        yaw = yaw + TURN_RAD + turn + (heading_bias + heading_drift) * STEP_M + jitter
        keep = math.sqrt(1.0 - decay**2)
        scale_drift = decay * scale_drift + n.scale_drift_std * keep * rng.standard_normal(runs)
        heading_drift = decay * heading_drift + n.yaw_drift_std_rad_per_m * keep * rng.standard_normal(runs)
    return np.stack([x, y, yaw], axis=1)


def test_propagated_covariance_matches_the_spread_of_simulated_runs():
    steps = 300  # 30 m
    path = _nominal_path(steps)
    covariance = DeadReckoningCovariance(NOISE)
    for previous, current in zip(path[:-1], path[1:], strict=True):
        covariance.step(previous, current, DT_S)
    predicted = covariance.pose_covariance().reshape(6, 6)[np.ix_([0, 1, 5], [0, 1, 5])]
    runs = _monte_carlo_final(steps, 4000, np.random.default_rng(3))
    measured = np.cov(runs.T)
    assert np.sqrt(np.diag(predicted)) == pytest.approx(np.sqrt(np.diag(measured)), rel=0.1)
    scale = math.sqrt(measured[0, 0] * measured[1, 1])
    assert predicted[0, 1] == pytest.approx(measured[0, 1], abs=0.1 * scale)


def test_scale_error_makes_position_error_grow_with_distance_not_its_root():
    straight = [Pose2D(0.1 * k, 0.0, 0.0) for k in range(201)]
    only_scale = DeadReckoningCovariance(
        DeadReckoningNoise(0.03, 0.0, 0.0, 0.0, 0.0, step_scale_std=0.0, yaw_step_std_rad_per_m=0.0)
    )
    stds = []
    for k, (previous, current) in enumerate(zip(straight[:-1], straight[1:], strict=True), start=1):
        only_scale.step(previous, current, DT_S)
        if k in (100, 200):
            stds.append(math.sqrt(only_scale.pose_covariance()[0]))
    assert stds == pytest.approx([0.3, 0.6])  # 3 % of 10 m, of 20 m


def test_covariances_are_symmetric_with_unobserved_axes_marked():
    covariance = DeadReckoningCovariance()
    pose = covariance.pose_covariance().reshape(6, 6)
    assert np.all(pose[:2, :2] == 0) and pose[5, 5] == 0  # no motion yet, no error yet
    covariance.step(Pose2D(0, 0, 0), Pose2D(1.0, 0.0, 0.1), 1.0)
    pose = covariance.pose_covariance().reshape(6, 6)
    np.testing.assert_allclose(pose, pose.T)
    assert np.all(np.linalg.eigvalsh(pose) >= 0) and pose[0, 0] > 0 and pose[5, 5] > 0
    assert [pose[a, a] for a in (2, 3, 4)] == [UNOBSERVED_VARIANCE] * 3
    twist = covariance.twist_covariance(1.0, 0.0).reshape(6, 6)
    assert twist[0, 0] > twist[1, 1] > 0 and twist[5, 5] > 0


def test_negative_noise_is_a_config_error():
    with pytest.raises(GuideNavError, match="scale_bias_std"):
        DeadReckoningNoise(scale_bias_std=-0.01)


def test_a_very_long_drive_never_reports_more_than_a_heading_lost_and_the_distance_driven():
    covariance = DeadReckoningCovariance(DeadReckoningNoise(yaw_bias_std_rad_per_m=0.01))
    straight = [Pose2D(0.1 * k, 0.0, 0.0) for k in range(4001)]  # 400 m: 4 rad of linearised std
    for previous, current in zip(straight[:-1], straight[1:], strict=True):
        covariance.step(previous, current, DT_S)
    pose = covariance.pose_covariance().reshape(6, 6)
    assert pose[5, 5] == pytest.approx(math.pi**2 / 3)  # unknown
    assert pose[0, 0] <= 400.0**2 / 2 + 1e-6 and pose[1, 1] <= 400.0**2 / 2 + 1e-6
    assert np.all(np.linalg.eigvalsh(pose) >= -1e-9)


def test_standing_still_gathers_no_error_however_long_and_turning_does():
    covariance = DeadReckoningCovariance()
    here = Pose2D(3.0, 1.0, 0.5)
    covariance.step(Pose2D(0.0, 0.0, 0.0), here, 5.0)
    before = covariance.pose_covariance().copy()
    for _ in range(6000):  # ten minutes at 10 Hz, standing
        covariance.step(here, here, 0.1)
    np.testing.assert_array_equal(covariance.pose_covariance(), before)
    turned = Pose2D(3.0, 1.0, 0.5 + math.pi / 2)
    covariance.step(here, turned, 2.0)  # a turn on the spot
    assert covariance.pose_covariance()[35] > before[35]


def test_the_heading_variance_grows_with_distance_and_turns_and_never_falls():
    spread = odometry_spread(seconds=90.0, runs=2)  # the drive's commands, with its stops and turns
    yaw = spread.predicted_std[:, 2]
    assert np.all(np.diff(yaw) >= -1e-12)
    moving = np.diff(spread.travelled_m) > 1e-6
    assert np.all(np.diff(yaw)[moving] > 0)  # every metre adds to it


def test_the_simulators_odometry_spread_over_six_minutes_is_what_the_bag_says():
    """The propagated sigma against the RMS odometry error of simulated robots over the 6-minute
    drive of ``eval.odometry_spread`` (experiments/covariance_plot.py runs 200 of them at 10 Hz;
    within 15 % there). Here 20 runs recorded at 5 Hz (quick): their RMS is itself uncertain by
    about 1 / sqrt(2 * 20) = 16 %, so the tolerance is 50 %; the old time-driven model's 1.8 rad of
    yaw (capped) was 3.4 times the spread."""
    spread = odometry_spread(seconds=360.0, runs=20, dt_s=0.2, substeps=1)
    for t in (60.0, 180.0, 360.0):
        k = int(np.searchsorted(spread.t_s, t - 1e-6))
        position = np.hypot(*spread.predicted_std[k, :2]) / np.hypot(*spread.empirical_rms[k, :2])
        heading = spread.predicted_std[k, 2] / spread.empirical_rms[k, 2]
        assert 1 / 1.5 < position < 1.5 and 1 / 1.5 < heading < 1.5, (t, position, heading)
    assert spread.predicted_std[-1, 2] < 1.0  # six minutes on, the heading is still worth fusing
