"""The simulated base: lag, latency, drift and odometry behave as configured."""

import dataclasses
import math

import numpy as np
import pytest

from guidenav.sim.robot import RobotConfig, SimRobot
from guidenav.types import Command

EXACT = RobotConfig(v_noise_frac=0.0, w_noise_std=0.0, yaw_drift_rad_per_m_max=0.0, odom_noise_frac=0.0,
                    odom_yaw_noise_std=0.0, odom_scale_bias_max=0.0, odom_scale_noise_std=0.0,
                    odom_yaw_noise_per_m_std=0.0, odom_turn_noise_std=0.0)


def drive(robot: SimRobot, cmd: Command, seconds: float, dt: float = 0.05) -> None:
    for _ in range(round(seconds / dt)):
        robot.send(cmd)
        robot.step(dt)


def test_straight_line_reaches_commanded_speed_with_lag():
    robot = SimRobot(EXACT, 0.0, 0.0, 0.0)
    drive(robot, Command(1.0, 0.0), 0.2)
    assert robot.state.v < 0.6  # still accelerating: latency + first-order lag
    drive(robot, Command(1.0, 0.0), 3.0)
    assert robot.state.v == pytest.approx(1.0, abs=0.01)
    assert robot.state.y == pytest.approx(0.0, abs=1e-9)
    assert 2.3 < robot.state.x < 3.2


def test_command_latency_delays_the_response():
    robot = SimRobot(RobotConfig(**{**EXACT.__dict__, "latency_s": 0.3}), 0.0, 0.0, 0.0)
    robot.send(Command(1.0, 0.0))
    for _ in range(5):  # 0.25 s < latency
        robot.step(0.05)
    assert robot.state.v == 0.0
    for _ in range(4):
        robot.step(0.05)
    assert robot.state.v > 0.0


def test_turning_on_the_spot_and_yaw_drift():
    robot = SimRobot(EXACT, 0.0, 0.0, 0.0)
    drive(robot, Command(0.0, 0.5), 4.0)
    assert robot.state.yaw == pytest.approx(4.0 * 0.5 - 0.5 * 0.15 - 0.5 * 0.1, abs=0.1)
    assert math.hypot(robot.state.x, robot.state.y) < 1e-9
    drifting = SimRobot(RobotConfig(**{**EXACT.__dict__, "yaw_drift_rad_per_m_max": 0.02}), 0.0, 0.0, 0.0)
    drive(drifting, Command(0.0, 0.0), 10.0)
    assert drifting.state.yaw == 0.0  # a robot standing still does not turn
    drive(drifting, Command(1.0, 0.0), 10.0)
    assert abs(drifting.state.yaw) > 0.0 and abs(drifting.state.yaw) <= 0.02 * 10.0 + 1e-6  # per metre
    assert drifting.odometry().yaw == pytest.approx(0.0)  # wheel odometry does not see the drift


def test_odometry_is_exact_without_noise_and_drifts_with_it():
    exact = SimRobot(EXACT, 5.0, 5.0, 0.0)
    drive(exact, Command(0.8, 0.2), 5.0)
    odom = exact.odometry()
    travelled = math.hypot(exact.state.x - 5.0, exact.state.y - 5.0)
    assert math.hypot(odom.x, odom.y) == pytest.approx(travelled, rel=1e-3)
    noisy = SimRobot(RobotConfig(odom_noise_frac=0.05, yaw_drift_rad_per_m_max=0.0), 0.0, 0.0, 0.0, seed=3)
    drive(noisy, Command(0.8, 0.0), 10.0)
    o = noisy.odometry()
    assert math.hypot(o.x - noisy.state.x, o.y - noisy.state.y) > 1e-3
    assert RobotConfig(odometry=False) and SimRobot(RobotConfig(odometry=False), 0, 0, 0).odometry() is None


def test_place_stops_the_robot_where_it_is_put():
    robot = SimRobot(EXACT, 0.0, 0.0, 0.0)
    drive(robot, Command(1.0, 0.0), 2.0)
    robot.place(3.0, 4.0, 1.0)
    assert (robot.state.x, robot.state.y, robot.state.yaw, robot.state.v) == (3.0, 4.0, 1.0, 0.0)
    robot.step(0.1)
    assert robot.state.v == 0.0


def test_odometry_scale_bias_is_within_three_percent_and_differs_between_seeds():
    biases = [SimRobot(RobotConfig(), 0.0, 0.0, 0.0, seed=k).odom_scale_bias for k in range(200)]
    assert all(abs(b) <= 0.03 for b in biases)
    assert len(set(biases)) == len(biases)
    assert max(biases) > 0.02 and min(biases) < -0.02  # it spans the range, not a sliver of it
    assert SimRobot(RobotConfig(), 0, 0, 0, seed=7).odom_scale_bias == SimRobot(RobotConfig(), 0, 0, 0,
                                                                                seed=7).odom_scale_bias


def test_scale_bias_is_what_the_odometry_reports():
    robot = SimRobot(dataclasses.replace(EXACT, odom_scale_bias_max=0.03), 0.0, 0.0, 0.0, seed=5)
    assert robot.odom_scale_bias != 0.0
    drive(robot, Command(1.0, 0.0), 10.0)
    assert robot.odometry().x / robot.state.x == pytest.approx(1.0 + robot.odom_scale_bias, abs=1e-9)


def test_teach_and_repeat_robots_of_a_route_draw_different_biases():
    """record_teach seeds its robot with route seed + 1, run_closed_loop with route seed + 11."""
    for route_seed in (0, 3, 500, 1234):
        teach = SimRobot(RobotConfig(), 0, 0, 0, seed=route_seed + 1).odom_scale_bias
        repeat = SimRobot(RobotConfig(), 0, 0, 0, seed=route_seed + 11).odom_scale_bias
        assert teach != repeat


def _errors_over_10_m(config: RobotConfig, seeds: range) -> tuple[np.ndarray, np.ndarray]:
    """Relative distance error and heading error (rad) of the odometry after 10 m straight at 1 m/s."""
    scale, heading = [], []
    for seed in seeds:
        robot = SimRobot(config, 0.0, 0.0, 0.0, seed=seed)
        drive(robot, Command(1.0, 0.0), 10.0, dt=0.1)
        odom, true_m = robot.odometry(), robot.state.x
        scale.append(math.hypot(odom.x, odom.y) / true_m - 1.0)
        heading.append(odom.yaw)
    return np.asarray(scale), np.asarray(heading)


def test_correlated_odometry_noise_does_not_average_out_over_10_m():
    seeds = range(40)
    white = dataclasses.replace(EXACT, odom_noise_frac=0.02, odom_yaw_noise_std=0.005)
    correlated = dataclasses.replace(EXACT, odom_scale_noise_std=0.02, odom_yaw_noise_per_m_std=0.005)
    w_scale, w_heading = _errors_over_10_m(white, seeds)
    c_scale, c_heading = _errors_over_10_m(correlated, seeds)
    rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
    assert rms(w_scale) < 0.005  # white noise per 0.1 s: ~0.15 % left after 10 m
    assert rms(c_scale) > 0.012  # correlated: most of its 2 % std is still there
    assert rms(c_scale) > 5 * rms(w_scale)
    assert rms(c_heading) > 5 * rms(w_heading)
    assert rms(c_heading) > 0.025  # ~0.005 rad/m held for 10 m


def test_correlated_odometry_noise_decorrelates_over_its_time_constant():
    """The Gauss-Markov error wanders: over several time constants it is not one fixed bias."""
    cfg = dataclasses.replace(EXACT, odom_scale_noise_std=0.02, odom_noise_tau_s=2.0)
    robot = SimRobot(cfg, 0.0, 0.0, 0.0, seed=1)
    values = []
    for _ in range(2000):  # 200 s = 100 time constants
        robot.step(0.1)
        values.append(robot._scale_err.value)
    values = np.asarray(values)
    assert 0.015 < values.std() < 0.025  # its stationary std
    lag = 200  # 20 s = 10 time constants apart: uncorrelated
    assert abs(np.corrcoef(values[:-lag], values[lag:])[0, 1]) < 0.3
    assert np.corrcoef(values[:-1], values[1:])[0, 1] > 0.9  # 0.1 s apart: nearly the same
