"""Path blocked: stop, tell, wait, go on.

Something in the walking corridor (a person stepping across, a bin put out, a parked scooter)
must stop the robot before the traveller walks into it, and the traveller must be told why it
stopped. Depth, where the camera has it (a RealSense, the simulator's depth render), serves this
stop and nothing else: localization stays vision-only.

- ``corridor_obstacle``: the nearest depth point inside the walking corridor ahead of the robot
  (``corridor_width_m`` wide, from ``ground_clearance_m`` to ``corridor_height_m`` high, in the
  robot frame through the camera mount), or ``inf`` when the corridor is clear. A few stray
  pixels are noise, so it takes ``min_points`` of them, and the distance is their low percentile.
  Heights are measured from the floor as this depth frame sees it (``floor_plane``): a walking
  robot's camera pitches and rolls by degrees with each step, and through the static mount the
  floor 3 m ahead would rise 0.1-0.2 m at a 2-4 deg pitch, over the clearance, and stop the
  robot for nothing.
- ``appearance_obstacle``: without depth, a vision-only cue. The lower centre of the image, where
  the corridor's floor is, against the same region of the keyframe the robot is localized at:
  a large share of cells that differ strongly (after each image's own brightness and contrast are
  taken out) is something standing there that was not there at teach time.
- ``PathMonitor``: the stop distance grows with speed (the distance a comfortable deceleration
  needs, plus reaction), so a robot at walking pace stops before the obstacle; the block holds
  until the corridor has been clear for ``clear_for_s``, so a person still stepping out of the
  way does not make it lurch off and stop again.

The safety layer acts on the monitor's verdict (``SafetyInputs.obstacle_m``): while the path
is blocked the robot never speeds up, the path follower brakes onto ``standoff_m`` short of the
obstacle within the speed profile's limits, and an obstacle closer than ``hard_stop_distance``
(a person stepping in at arm's length) stops it at once, at the emergency deceleration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from guidenav.config import check_ranges, setting
from guidenav.errors import GuideNavError
from guidenav.mounting import CameraMount
from guidenav.types import CameraIntrinsics

PATH_MODES = ("depth", "vision", "off")
DEPTH_STRIDE = 4  # every 4th pixel in both directions: 1/16 of the depth image is plenty for a corridor


@dataclass(frozen=True)
class PathBlockedConfig:
    # depth: the corridor check on the frames' depth; a frame without depth is no check, and repeat
    # fails closed on it (a source that declares no depth is refused at start, a depth frame missing
    # later stops the robot: safety ``no_depth``); vision: the vision-only cue on every frame (depth
    # unused); off: no path-blocked stop. Only vision or off, said in so many words, runs without depth
    mode: str = setting("depth", choices=PATH_MODES)
    corridor_width_m: float = setting(0.9, gt=0, le=5)
    corridor_height_m: float = setting(1.8, gt=0, le=5)
    ground_clearance_m: float = setting(0.12, ge=0, le=1)  # lower is floor, curb edge or a kerb ramp
    max_range_m: float = setting(6.0, gt=0, le=100)  # depth beyond this is not trusted
    # corridor pixels (after the stride) that make an obstacle
    min_points: int = setting(20, ge=1, le=4096 * 4096)
    # the path is blocked by an obstacle this close (from the camera): at standstill, and further
    # with speed, by what the speed profile needs to brake onto ``standoff_m`` (v^2 / 2 decel + v * reaction)
    stop_distance_m: float = setting(1.0, gt=0, le=20)
    decel: float = setting(0.3, gt=0, le=3)  # m/s^2, as the comfortable decelerations
    reaction_s: float = setting(0.3, ge=0, le=5)
    standoff_m: float = setting(0.8, ge=0, le=10)  # the robot brakes onto this far short of the obstacle
    # closer than this (plus what an emergency stop needs at the speed): stop now, at the emergency
    # deceleration; a person who steps in at arm's length is an emergency
    hard_stop_m: float = setting(0.5, ge=0, le=10)
    clear_for_s: float = setting(2.0, ge=0, le=60)  # the corridor clear this long: go on
    # the floor's plane is fitted in each depth frame, from the points near the nominal floor
    # within ``floor_reach_m`` ahead, and heights are taken from it; a fit that tilts more than
    # ``floor_max_tilt_deg`` or lifts by more than ``floor_max_offset_m`` (a step, a low obstacle
    # filling the view) is not believed, and the nominal floor of the mount is used. 0: no fit
    floor_max_tilt_deg: float = setting(6.0, ge=0, le=30)
    floor_max_offset_m: float = setting(0.05, ge=0, le=0.5)
    floor_reach_m: float = setting(2.5, gt=0.5, le=20)
    floor_min_points: int = setting(60, ge=3, le=4096 * 4096)
    # the vision-only cue: cells of the lower-centre region that differ by more than ``cell_z``
    # standard deviations; more than ``changed_share`` of them is an obstacle
    cell_z: float = setting(1.0, gt=0, le=100)
    changed_share: float = setting(0.5, gt=0, le=1)

    def __post_init__(self) -> None:
        if self.mode in (False, "False"):  # YAML reads an unquoted ``--set safety.path.mode=off`` as false
            object.__setattr__(self, "mode", "off")
        check_ranges(self, "safety.path")
        if not self.hard_stop_m <= self.standoff_m <= self.stop_distance_m:
            raise GuideNavError("safety.path needs hard_stop_m <= standoff_m <= stop_distance_m")

    def stop_distance(self, speed_m_s: float) -> float:
        return self._stopping(self.stop_distance_m, speed_m_s, self.decel)

    def hard_stop_distance(self, speed_m_s: float, emergency_decel: float) -> float:
        return self._stopping(self.hard_stop_m, speed_m_s, emergency_decel)

    def _stopping(self, standing_m: float, speed_m_s: float, decel: float) -> float:
        """``standing_m`` plus the reaction and braking distance from ``speed_m_s`` at ``decel``."""
        v = max(0.0, speed_m_s) if math.isfinite(speed_m_s) else 0.0
        return standing_m + v * v / (2.0 * decel) + v * self.reaction_s


def corridor_obstacle(
    depth: np.ndarray, intrinsics: CameraIntrinsics, mount: CameraMount, config: PathBlockedConfig
) -> float:
    """Forward distance (m, from the camera) of what stands in the walking corridor; ``inf`` if clear.

    ``depth``: metres along the optical axis, (H, W), aligned with the colour image whose
    ``intrinsics`` these are; 0, negative or non-finite pixels carry no depth."""
    sub = np.asarray(depth, np.float32)[::DEPTH_STRIDE, ::DEPTH_STRIDE]
    rows, cols = np.mgrid[0 : depth.shape[0] : DEPTH_STRIDE, 0 : depth.shape[1] : DEPTH_STRIDE]
    sx, sy = depth.shape[1] / intrinsics.width, depth.shape[0] / intrinsics.height  # a depth of another size
    valid = np.isfinite(sub) & (sub > 0.0) & (sub < config.max_range_m)
    z = sub[valid]
    if z.size == 0:
        return math.inf
    u = (cols[valid] / sx - intrinsics.cx) / intrinsics.fx
    v = (rows[valid] / sy - intrinsics.cy) / intrinsics.fy
    optical = np.stack([u * z, v * z, z], axis=1)
    robot = optical @ mount.camera_to_robot().T
    height = robot[:, 2] + mount.height_m
    plane = floor_plane(robot, height, config)
    if plane is not None:
        robot, height = _levelled(robot, plane, mount.height_m)
    inside = (
        (robot[:, 0] > 0.0)
        & (np.abs(robot[:, 1]) <= 0.5 * config.corridor_width_m)
        & (height >= config.ground_clearance_m)
        & (height <= config.corridor_height_m)
    )
    ahead = robot[inside, 0]
    if ahead.size < config.min_points:
        return math.inf
    return float(np.percentile(ahead, 5))


def floor_plane(robot: np.ndarray, height: np.ndarray, config: PathBlockedConfig) -> np.ndarray | None:
    """The floor as this frame's depth sees it: ``height = a x + b y + c`` over the robot frame's
    points (``robot`` (N, 3), ``height`` above the nominal floor), or None where too few points
    lie near the nominal floor or the fit is not believable.

    The candidates are the points within 0.25 m of the nominal floor, 0.4 m to ``floor_reach_m``
    ahead and 1.5 m either side; a least-squares plane through them is refitted twice on the
    points within 2.5 robust sigmas (3 cm at least) of the last, so that a person's feet or a
    low box on the floor do not lift it. A camera's tilt error of a few degrees makes exactly
    such a plane in the nominal frame (height error = pitch x ahead + roll x left), the bob its
    offset."""
    if config.floor_max_tilt_deg <= 0:
        return None
    near = (
        (robot[:, 0] > 0.4)
        & (robot[:, 0] < config.floor_reach_m)
        & (np.abs(robot[:, 1]) < 1.5)
        & (np.abs(height) < 0.25)
    )
    if near.sum() < config.floor_min_points:
        return None
    design = np.column_stack([robot[near, 0], robot[near, 1], np.ones(int(near.sum()))])
    target = height[near]
    keep = np.ones(len(target), bool)
    plane = np.zeros(3)
    for _ in range(3):
        if keep.sum() < config.floor_min_points:
            return None
        plane = np.linalg.lstsq(design[keep], target[keep], rcond=None)[0]
        residual = target - design @ plane
        spread = 1.4826 * float(np.median(np.abs(residual[keep])))
        keep = np.abs(residual) <= max(0.03, 2.5 * spread)
    slope = math.tan(math.radians(config.floor_max_tilt_deg))
    if abs(plane[0]) > slope or abs(plane[1]) > slope or abs(plane[2]) > config.floor_max_offset_m:
        return None
    return plane


def _levelled(robot: np.ndarray, plane: np.ndarray, camera_height_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The points turned about the camera so that the fitted floor is level (their forward
    distance as the floor sees it), and their heights above that floor."""
    a, b, c = plane
    length = math.sqrt(a * a + b * b + 1.0)
    normal = np.array([-a, -b, 1.0]) / length
    axis = np.cross(normal, [0.0, 0.0, 1.0])  # turns the normal onto z
    sin, cos = float(np.linalg.norm(axis)), float(normal[2])
    cross = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    turn = np.eye(3) + cross + (cross @ cross) * ((1.0 - cos) / sin**2 if sin > 1e-12 else 0.0)
    level = robot @ turn.T  # ``robot`` is about the camera already: height = z + camera height
    return level, level[:, 2] - (c - camera_height_m) / length


def _normalised_cells(image: np.ndarray, grid: tuple[int, int]) -> np.ndarray:
    """The lower-centre region in cells, in units of the whole image's own brightness and contrast
    (the light of an evening changes the whole image; an obstacle changes the region)."""
    gray = (cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image).astype(np.float32)
    height, width = gray.shape
    region = gray[int(0.55 * height) :, int(0.3 * width) : int(0.7 * width)]
    cells = cv2.resize(region, grid, interpolation=cv2.INTER_AREA)
    return (cells - gray.mean()) / (gray.std() + 1e-3)


def appearance_obstacle(image: np.ndarray, keyframe_image: np.ndarray, config: PathBlockedConfig) -> bool:
    """The vision-only cue (module docstring): the lower centre of ``image`` differs strongly from
    the same region of the keyframe it is localized at."""
    if image.shape[:2] != keyframe_image.shape[:2]:
        size = (image.shape[1], image.shape[0])
        keyframe_image = cv2.resize(keyframe_image, size, interpolation=cv2.INTER_AREA)
    grid = (8, 6)
    changed = np.abs(_normalised_cells(image, grid) - _normalised_cells(keyframe_image, grid)) > config.cell_z
    return float(changed.mean()) > config.changed_share


class PathCheck:
    """This frame's obstacle distance for the safety layer: from its depth, else from the
    vision-only cue where that is on, else none (None: nothing to say about the path)."""

    def __init__(self, config: PathBlockedConfig, intrinsics: CameraIntrinsics, mount: CameraMount) -> None:
        self.config, self.intrinsics, self.mount = config, intrinsics, mount

    def obstacle(
        self,
        image: np.ndarray,
        depth: np.ndarray | None,
        keyframe_image: np.ndarray | None,
        intrinsics: CameraIntrinsics | None = None,
    ) -> float | None:
        """``intrinsics``: the live camera's, where the frame carries them (its depth is aligned
        to it), else the route's. The vision cue has no distance: it places what it sees at the
        standstill stop distance, a comfortable stop, never an emergency one."""
        c = self.config
        if c.mode == "depth" and depth is not None and depth.ndim == 2:
            return corridor_obstacle(depth, intrinsics or self.intrinsics, self.mount, c)
        if c.mode == "vision" and keyframe_image is not None:
            return c.stop_distance_m if appearance_obstacle(image, keyframe_image, c) else math.inf
        return None


class PathMonitor:
    """Blocked or not, from each frame's obstacle distance, with the stop distance and the hold."""

    def __init__(self, config: PathBlockedConfig | None = None) -> None:
        self.config = config or PathBlockedConfig()
        self.blocked = False
        self._clear_since: float | None = None

    def reset(self) -> None:
        self.blocked, self._clear_since = False, None

    def update(self, obstacle_m: float, speed_m_s: float, now: float) -> bool:
        """True while the path is blocked. ``obstacle_m``: this frame's ``corridor_obstacle``; NaN
        says nothing (the block, if any, holds)."""
        c = self.config
        if math.isnan(obstacle_m) or math.isnan(now):
            return self.blocked
        if not self.blocked:
            if obstacle_m <= c.stop_distance(speed_m_s):
                self.blocked, self._clear_since = True, None
            return self.blocked
        if obstacle_m <= c.stop_distance(0.0):
            self._clear_since = None
        elif self._clear_since is None:
            self._clear_since = now
        if self._clear_since is not None and now - self._clear_since >= c.clear_for_s:
            self.blocked, self._clear_since = False, None
        return self.blocked


__all__ = [
    "PATH_MODES",
    "floor_plane",
    "PathBlockedConfig",
    "PathCheck",
    "PathMonitor",
    "appearance_obstacle",
    "corridor_obstacle",
]
