"""The scripted trainer: teleoperates the simulated robot along a route and records a ROS 2 bag.

A human trainer does not drive a ruler-straight line: the robot weaves a little, speeds up
and slows down, slows for corners and now and then pauses. The recording (CompressedImage,
Odometry and CameraInfo in MCAP) is what a real robot's teach run leaves behind, and it is
then taught with ``bag:PATH#/camera/image_raw`` through the very same teach code as a real one.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from guidenav.config import setting
from guidenav.geometry import CAM_TO_ROBOT, pitch_rotation, wrap_angle
from guidenav.progress import progress_bar
from guidenav.recording.bag_writer import RECORD_IMAGE_TOPIC, RECORD_INFO_TOPIC, RECORD_ODOM_TOPIC, BagWriter
from guidenav.recording.odometry_noise import DeadReckoningNoise
from guidenav.sim.conditions import Conditions
from guidenav.sim.paths import Polyline
from guidenav.sim.pedestrians import Crowd
from guidenav.sim.render import CameraConfig, TownRenderer
from guidenav.sim.robot import RobotConfig, SimRobot
from guidenav.sim.world import Route, Town
from guidenav.types import Command, Frame


@dataclass(frozen=True)
class TrainerConfig:
    speed_m_s: float = 1.0
    speed_variation: float = 0.15  # std of the slowly wandering speed factor
    corner_speed_scale: float = 0.5
    corner_slow_radius_m: float = 3.5
    weave_amplitude_m: float = 0.15
    weave_wavelength_m: tuple[float, float] = (9.0, 22.0)
    lookahead_m: float = 1.6
    w_max: float = 0.6  # rad/s: a trainer turns a guide robot gently round a corner
    pause_probability_per_100m: float = 0.6  # brief stops (looking around, a passer-by)
    pause_s: tuple[float, float] = (1.0, 3.0)
    camera_hz: float = 10.0
    physics_substeps: int = 2
    compressed: bool = True  # CompressedImage (JPEG) keeps a 300 m bag near 50 MB; raw Image is 20x bigger
    timeout_factor: float = 3.0  # give up after this many times the nominal route duration
    # the bag's stamp of the first frame; None: the wall clock when the drive starts (whole
    # seconds), so that Foxglove and ROS tools show the day it was recorded, not 1970
    stamp_origin_s: float | None = None
    # a trainer marking by hand (the ``handmarks`` condition) presses the key this long after the
    # robot reached the spot, drawn per mark: a simple visual reaction time is 0.2-0.3 s, and
    # watching a moving robot, judging the spot and pressing a remote's key adds to it
    mark_reaction_s: tuple[float, float] = setting((0.3, 0.7), ge=0.0, le=3.0)


@dataclass(frozen=True)
class TeachRun:
    """What the teach run recorded plus the ground truth the metrics need."""

    bag: Path
    times_s: np.ndarray  # (N,) frame stamps as written in the bag (from ``stamp_origin_s``)
    poses: np.ndarray  # (N, 3) true x, y, yaw at each frame
    route: Route

    @property
    def path(self) -> Polyline:
        return Polyline(self.poses[:, :2])

    @property
    def arc_m(self) -> np.ndarray:
        """Distance driven up to each frame, the same arc length as ``path`` uses."""
        steps = np.linalg.norm(np.diff(self.poses[:, :2], axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(np.where(steps > 1e-6, steps, 0.0))])


def hand_marked(
    run: TeachRun, true_s: np.ndarray, reaction_s: tuple[float, float], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """When a trainer's key presses come for spots at arc lengths ``true_s`` of the teach run (the
    run's stamps), and how late each came (s): a reaction time, drawn per mark from
    ``reaction_s``, after the robot passed the spot. Where the robot is at the press is
    ``np.interp(pressed, run.times_s, run.arc_m)``: at walking speed 0.3-0.7 m on, and nothing
    on while it stood; the teach places the mark from the press (``teach.marks.backdated``)."""
    spots = np.asarray(true_s, np.float64).reshape(-1)
    arc, times = run.arc_m, run.times_s
    passed = times[np.clip(np.searchsorted(arc, spots, side="left"), 0, len(times) - 1)]
    delays = rng.uniform(reaction_s[0], reaction_s[1], spots.size)
    return passed + delays, delays


def teach_start_pose(route: Route) -> tuple[float, float, float]:
    p0, p1 = route.points[0], route.points[1]
    return float(p0[0]), float(p0[1]), math.atan2(p1[1] - p0[1], p1[0] - p0[0])


class _Weave:
    def __init__(self, cfg: TrainerConfig, rng: np.random.Generator) -> None:
        self.waves = [
            (cfg.weave_amplitude_m * w, rng.uniform(*cfg.weave_wavelength_m), rng.uniform(0, 2 * np.pi))
            for w in (0.7, 0.3)
        ]

    def __call__(self, s: float) -> float:
        return sum(a * math.sin(2 * math.pi * s / lam + ph) for a, lam, ph in self.waves)


def odometry_noise(config: RobotConfig) -> DeadReckoningNoise:
    """The simulated odometry's own error model, for the covariance its bag messages carry: the
    per-run biases are uniform (each std is its bound over sqrt 3), and the odometry does not see
    the true motion's heading drift per metre, which is therefore one of its heading biases."""
    return DeadReckoningNoise(
        scale_bias_std=config.odom_scale_bias_max / math.sqrt(3.0),
        scale_drift_std=config.odom_scale_noise_std,
        turn_std_per_sqrt_rad=config.odom_turn_noise_std,
        yaw_bias_std_rad_per_m=config.yaw_drift_rad_per_m_max / math.sqrt(3.0),
        yaw_drift_std_rad_per_m=config.odom_yaw_noise_per_m_std,
        drift_tau_s=config.odom_noise_tau_s,
        step_scale_std=config.odom_noise_frac,
        yaw_step_std_rad_per_m=config.odom_yaw_noise_std,
    )


def record_teach(
    town: Town,
    route: Route,
    bag_path: str | Path,
    *,
    conditions: Conditions | None = None,
    camera: CameraConfig | None = None,
    robot_config: RobotConfig | None = None,
    config: TrainerConfig | None = None,
    seed: int = 0,
    progress: bool = True,
) -> TeachRun:
    """Drive ``route`` in ``town`` and write the bag at ``bag_path`` (a directory, as ros2 bag makes)."""
    cfg = config or TrainerConfig()
    camera = camera or CameraConfig()
    conditions = conditions or Conditions()
    rng = np.random.default_rng(seed)
    line = Polyline(route.points)
    corners = route.corner_distances_m()
    weave = _Weave(cfg, rng)
    robot = SimRobot(robot_config or RobotConfig(), *teach_start_pose(route), seed=seed + 1)
    crowd = Crowd(line, conditions.pedestrians, seed + 2) if conditions.pedestrians else None
    dt = 1.0 / cfg.camera_hz
    n_pauses = rng.poisson(cfg.pause_probability_per_100m * line.length_m / 100.0)
    pauses = sorted(
        (float(s), float(rng.uniform(*cfg.pause_s))) for s in rng.uniform(5, line.length_m - 5, n_pauses)
    )
    speed_factor, s_prev, paused_until = 1.0, 0.0, -1.0
    times, poses = [], []
    limit_s = cfg.timeout_factor * line.length_m / (cfg.speed_m_s * cfg.corner_speed_scale)
    intr = camera.intrinsics()
    camera_to_base = CAM_TO_ROBOT @ pitch_rotation(math.radians(camera.pitch_deg)).T
    mount_xyz = (0.0, 0.0, camera.height_m)
    bar = progress_bar(
        total=int(line.length_m),
        unit="m",
        desc=f"teach drive {route.name}",
        file=sys.stderr,
        disable=not progress,
    )
    with (
        TownRenderer(town, conditions, camera, seed=seed + 3) as renderer,
        BagWriter(bag_path, "mcap", odometry_noise=odometry_noise(robot.config)) as bag,
    ):
        k = 0
        origin_s = float(math.floor(time.time())) if cfg.stamp_origin_s is None else cfg.stamp_origin_s
        while True:
            t = k * dt  # simulated time; the bag's stamp is origin_s + t
            stamp = origin_s + t
            st = robot.state
            proj = line.project(st.x, st.y, (s_prev - 3.0, s_prev + 6.0))
            bar.update(int(proj.s_m) - bar.n)
            s_prev = proj.s_m
            image = renderer.render(
                st.x,
                st.y,
                st.yaw,
                yaw_rate=st.w,
                pedestrians=crowd.positions(t) if crowd else None,
                time_s=t,
            )
            frame = Frame(image, stamp, k, robot.odometry(), intr)
            if k == 0:  # the mount: base_link -> camera (its body frame) -> camera_optical
                bag.write_camera_mount(stamp, mount_xyz, camera_to_base)
            bag.write_camera_info(RECORD_INFO_TOPIC, stamp, intr)  # with every image, as drivers publish it
            bag.write_image(RECORD_IMAGE_TOPIC, frame, compressed=cfg.compressed)
            if frame.odometry is not None:
                bag.write_odometry(RECORD_ODOM_TOPIC, stamp, frame.odometry)
            times.append(stamp)
            poses.append((st.x, st.y, st.yaw))
            if proj.s_m >= line.length_m - 0.15 or t > limit_s:
                break
            if pauses and proj.s_m >= pauses[0][0]:
                paused_until = t + pauses.pop(0)[1]
            speed_factor += 0.1 * (1.0 - speed_factor) + cfg.speed_variation * 0.3 * rng.standard_normal()
            speed_factor = float(np.clip(speed_factor, 0.7, 1.3))
            command = _steer(cfg, line, weave, corners, st.x, st.y, st.yaw, proj.s_m, speed_factor)
            if t < paused_until:
                command = Command(0.0, 0.0, "pause")
            robot.send(command)
            for _ in range(cfg.physics_substeps):
                robot.step(dt / cfg.physics_substeps)
            k += 1
    bar.close()
    return TeachRun(Path(bag_path), np.array(times), np.array(poses), route)


def _steer(
    cfg: TrainerConfig,
    line: Polyline,
    weave: _Weave,
    corners: np.ndarray,
    x: float,
    y: float,
    yaw: float,
    s: float,
    speed_factor: float,
) -> Command:
    """Pure pursuit on the weaving line, slower near corners and at the end."""
    st = min(s + cfg.lookahead_m, line.length_m)
    h = line.heading_at(st)
    target = line.point_at(st) + weave(st) * np.array([-math.sin(h), math.cos(h)])
    dx, dy = target[0] - x, target[1] - y
    alpha = wrap_angle(math.atan2(dy, dx) - yaw)
    dist = math.hypot(dx, dy)
    v = cfg.speed_m_s * speed_factor
    if corners.size and float(np.min(np.abs(corners - s))) < cfg.corner_slow_radius_m:
        v *= cfg.corner_speed_scale
    v *= float(np.clip((line.length_m - s) / 1.5, 0.25, 1.0))
    v *= max(0.2, math.cos(alpha))
    w = float(np.clip(2.0 * v * math.sin(alpha) / max(dist, 0.3), -cfg.w_max, cfg.w_max))
    return Command(v, w, "trainer")
