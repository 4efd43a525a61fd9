"""The simulator's odometry error over a long drive: its Monte Carlo spread against the covariance
the bag writer propagates for it.

One commanded drive (``drive_commands``: straights at walking pace, curves and turns on the spot
both ways, and stops) is run by many simulated robots (``sim.robot.SimRobot``), each with its own
seed and so its own odometry errors and heading drift. Each run's odometry error is its
odometry pose against its true pose (both start at the origin). The covariance
(``recording.odometry_noise.DeadReckoningCovariance``, with ``sim.trainer.odometry_noise``'s
parameters) is propagated along one run's odometry, at the rate the bag writer records it, as
the writer does. Its sigma is compared with the root mean square of the errors over the runs
(the second moment about zero: a covariance must cover the error, biases included).

``tests/recording/test_odometry_noise.py`` checks the match; ``experiments/covariance_plot.py``
plots it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from guidenav.geometry import wrap_angle
from guidenav.recording.odometry_noise import DeadReckoningCovariance
from guidenav.sim.robot import RobotConfig, SimRobot
from guidenav.sim.trainer import odometry_noise
from guidenav.types import Command, Pose2D

RECORD_DT_S = 0.1  # one odometry message per camera frame (10 Hz), as the teach bags have
SUBSTEPS = 2  # physics steps per message (sim.trainer.TrainerConfig.physics_substeps)
# one block of the drive: (seconds, v m/s, w rad/s); left and right, curves and turns on the spot
BLOCK = (
    (25.0, 0.8, 0.0),
    (4.0, 0.5, 0.4),  # a curve to the left, about 90 degrees
    (5.0, 0.0, 0.0),  # a stop (a curb): nothing may grow
    (20.0, 0.8, 0.0),
    (4.0, 0.5, -0.4),  # and to the right
    (15.0, 0.8, 0.0),
    (3.0, 0.0, 0.5),  # a turn on the spot
    (10.0, 0.0, 0.0),
)


def drive_commands(seconds: float, dt_s: float = RECORD_DT_S) -> list[Command]:
    """The command for each recorded step (``dt_s``) of a ``seconds`` drive: ``BLOCK`` over and over."""
    out: list[Command] = []
    while len(out) * dt_s < seconds:
        for length, v, w in BLOCK:
            out += [Command(v, w, "drive")] * round(length / dt_s)
    return out[: round(seconds / dt_s)]


@dataclass(frozen=True)
class Spread:
    t_s: np.ndarray  # (T,) time of each recorded step
    predicted_std: np.ndarray  # (T, 3) sigma of x, y, yaw from the propagated covariance
    empirical_rms: np.ndarray  # (T, 3) root mean square of the runs' odometry errors
    travelled_m: np.ndarray  # (T,) distance driven by the run the covariance was propagated on
    runs: int


def _run(
    commands: list[Command], seed: int, config: RobotConfig, dt_s: float, substeps: int
) -> tuple[np.ndarray, np.ndarray, list[Pose2D]]:
    """(odometry errors (T, 3), distance travelled (T,), odometry poses) of one robot."""
    robot = SimRobot(config, 0.0, 0.0, 0.0, seed=seed)
    errors, travelled, poses, walked = [], [], [], 0.0
    for command in commands:
        robot.send(command)
        for _ in range(substeps):
            robot.step(dt_s / substeps)
            walked += abs(robot.state.v) * dt_s / substeps
        odom, true = robot.odometry(), robot.state
        assert odom is not None  # the configuration offers odometry
        errors.append((odom.x - true.x, odom.y - true.y, wrap_angle(odom.yaw - true.yaw)))
        travelled.append(walked)
        poses.append(odom)
    return np.asarray(errors), np.asarray(travelled), poses


def odometry_spread(
    seconds: float = 360.0,
    runs: int = 200,
    config: RobotConfig | None = None,
    dt_s: float = RECORD_DT_S,
    substeps: int = SUBSTEPS,
) -> Spread:
    """The predicted sigma and the Monte Carlo spread of the odometry error over a drive, recorded
    every ``dt_s`` (the simulator stepping ``substeps`` times in between)."""
    config = config or RobotConfig()
    commands = drive_commands(seconds, dt_s)
    errors, travelled, poses = [], None, None
    for seed in range(runs):
        e, walked, odometry = _run(commands, seed, config, dt_s, substeps)
        errors.append(e)
        if travelled is None:
            travelled, poses = walked, odometry
    assert travelled is not None and poses is not None
    covariance = DeadReckoningCovariance(odometry_noise(config))
    predicted, previous = [], Pose2D(0.0, 0.0, 0.0)
    for pose in poses:
        covariance.step(previous, pose, dt_s)
        planar = covariance.pose_covariance().reshape(6, 6)[np.ix_([0, 1, 5], [0, 1, 5])]
        predicted.append(np.sqrt(np.diag(planar)))
        previous = pose
    rms = np.sqrt(np.mean(np.square(np.stack(errors)), axis=0))
    t = dt_s * np.arange(1, len(commands) + 1)
    return Spread(t, np.asarray(predicted), rms, travelled, runs)


__all__ = ["BLOCK", "RECORD_DT_S", "Spread", "drive_commands", "odometry_spread"]
