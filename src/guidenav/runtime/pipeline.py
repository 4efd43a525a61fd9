"""The one per-frame code path of repeat: descriptor -> localizer -> relative pose -> controller -> safety.

``RepeatPipeline.step(frame, now)`` is called by the live loop, the benchmark and the
simulator alike, so what is measured is what drives the robot. The pipeline holds a
``SafeDriver``, never a bare robot: every command it produces has passed the safety layer
and has been sent by the time ``step`` returns.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np
from tqdm import tqdm

from guidenav.config import dataclass_from_dict
from guidenav.control.controller import ControlContext, Controller, ControllerConfig
from guidenav.control.safety import SafeDriver, SafetyConfig, SafetyInputs, SafetyLayer
from guidenav.errors import GuideNavError, MapFileError
from guidenav.geometry import compose, relative_odometry
from guidenav.localization.localizer import Localizer, LocalizerConfig
from guidenav.localization.target_tracker import TargetTracker, TargetTrackerConfig
from guidenav.mapping.map_store import MapStore
from guidenav.mapping.topomap import TopoMap
from guidenav.perception.descriptors import GlobalDescriptor, create_descriptor
from guidenav.perception.descriptors.base import fingerprint
from guidenav.perception.relative_pose import PoseConfig, RelativePoseEstimator
from guidenav.perception.twoview.mounting import CameraMount
from guidenav.runtime.robots import Robot, create_robot
from guidenav.types import (
    Belief,
    CameraIntrinsics,
    Command,
    Frame,
    LocalizerState,
    Odometry,
    Pose2D,
    PoseEstimate,
    RoutePosition,
    ScaleSource,
)

STAGES = ("descriptor", "localizer", "pose", "control", "total")


class DescriptorStage(Protocol):
    def describe(self, images: list[np.ndarray]) -> np.ndarray: ...


class LocalizerStage(Protocol):
    def update(
        self, descriptor: np.ndarray, odom_delta_m: float | None = None,
        route_position: RoutePosition | None = None,
    ) -> Belief: ...


class PoseStage(Protocol):
    def estimate(
        self, current_image: np.ndarray, keyframe_index: int, scale_hint_m: float | None = None
    ) -> PoseEstimate: ...


@dataclass(frozen=True)
class RouteContext:
    """What the pipeline needs to know about the taught route besides descriptors.

    ``distances_m``: distance along the route per keyframe (zeros without teach odometry).
    ``turn_angles_rad``: heading change from each keyframe to the next, None without
    odometry. ``image_size``: (width, height) of the keyframe images; live frames are
    resized to it so that descriptors and features see the same scale as at teach time.
    """

    distances_m: np.ndarray
    turn_angles_rad: np.ndarray | None
    image_size: tuple[int, int] | None
    keyframe_odometry: tuple[Odometry, ...] | None = None  # teach odometry per keyframe, None without


@dataclass(frozen=True)
class PipelineConfig:
    turn_lookahead_keyframes: int = 4  # route heading change summed over this many keyframes past the subgoal
    announce_turn_rad: float = 0.6  # ~35 deg ahead: tell the traveller a turn is coming
    move_while_localizing: bool = False  # wait, standing, until the localizer knows where it is
    warm_features: bool = True  # extract every keyframe's features at load, not on first use in the loop
    # torch intra-op threads (0: torch's default). One thread, because on a 2-core robot computer
    # the capture thread, the ROS/DDS stack and other processes share the cores, and two torch
    # threads that wait on each other made XFeat's p95 several times worse than one (measured
    # on this machine under load: median 88 ms with 1 thread vs 757 ms with 2).
    torch_threads: int = 1
    # Anchor: the keyframe the image is compared with. With teach odometry and a metric pose, it is
    # the furthest keyframe up to the subgoal whose taught heading is within anchor_max_turn_rad
    # of the current node's, and the subgoal's pose follows from it by the taught odometry. Round a
    # corner the subgoal keyframe looks where the robot does not yet look (a 70-degree lens shares
    # almost nothing with a view turned 70 degrees) and its relative pose is garbage, while the
    # keyframe at the corner still overlaps.
    anchor_max_turn_rad: float = 0.35  # ~20 deg
    chain_through_anchor: bool = True  # False: compare with the subgoal itself (the paper's way)
    # With a metric pose (tracked or not), steer at the taught keyframe at least this far ahead of
    # the robot (pure pursuit); 0: steer at the target itself.
    pursuit_lookahead_m: float = 1.2
    pursuit_search_back_m: float = 4.0  # the keyframe nearest the robot is sought this far back of the target
    route_position_feedback: bool = True  # the tracked pose tells the localizer where along the route it is

    def __post_init__(self) -> None:
        for name in ("pursuit_lookahead_m", "pursuit_search_back_m", "anchor_max_turn_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise GuideNavError(f"pipeline.{name} must be a number >= 0, got {value}")


@dataclass(frozen=True)
class StepResult:
    """One tick: the command sent, what the stages said, and how long each took."""

    command: Command
    belief: Belief | None
    pose: PoseEstimate | None
    timings_ms: dict[str, float]
    events: tuple[str, ...] = ()
    fresh: bool = False
    frame_index: int | None = None
    yaw_ahead_rad: float = 0.0
    target: int | None = None  # the keyframe whose pose ``pose`` is (subgoal, anchor or pursuit point)


def _along_taught(pose_of_a: Pose2D, odometry: tuple[Odometry, ...], a: int, b: int) -> Pose2D:
    """Keyframe ``b``'s pose in the frame where keyframe ``a`` sits at ``pose_of_a``, by teach odometry."""
    return compose(pose_of_a, relative_odometry(odometry[a], odometry[b]))


def _no_pose(reason: str) -> PoseEstimate:
    return PoseEstimate(valid=False, pose=None, scale_source=ScaleSource.UNIT, reason=reason)


@dataclass
class _Memory:
    belief: Belief | None = None
    pose: PoseEstimate | None = None
    last_now: float | None = None
    last_odometry: Any = None
    turn_announced: bool = False
    frame_index: int | None = None
    pose_estimated: bool = False  # the pose stage ran on the latest frame (not skipped: lost/localizing)
    yaw_ahead: float = 0.0  # teach yaw change ahead of the latest belief
    target: int | None = None  # keyframe the latest pose refers to
    route_position: RoutePosition | None = None  # where the tracked pose put the robot on the latest frame


class RepeatPipeline:
    def __init__(
        self,
        descriptor: DescriptorStage,
        localizer: LocalizerStage,
        pose_estimator: PoseStage,
        controller: Controller,
        driver: SafeDriver,
        route: RouteContext,
        config: PipelineConfig | None = None,
        tracker: TargetTracker | None = None,
    ) -> None:
        self.descriptor = descriptor
        self.localizer = localizer
        self.pose_estimator = pose_estimator
        self.controller = controller
        self.driver = driver
        self.route = route
        self.config = config or PipelineConfig()
        # None: a disabled tracker, which passes the visual pose to the controller as it is
        self.tracker = tracker or TargetTracker(TargetTrackerConfig(enabled=False))
        self.keyframe_images: list[np.ndarray] = []  # for the rerun log; set by build_pipeline
        self._memory = _Memory()

    def _prepare(self, image: np.ndarray) -> np.ndarray:
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise GuideNavError(f"repeat expects RGB uint8 (H, W, 3) frames, got {image.dtype} {image.shape}")
        if self.route.image_size is None:
            return image
        width, height = self.route.image_size
        if image.shape[1] == width and image.shape[0] == height:
            return image
        if abs(image.shape[1] / image.shape[0] - width / height) > 0.02:
            raise GuideNavError(
                f"live frames are {image.shape[1]}x{image.shape[0]} but the route was taught at "
                f"{width}x{height}; "
                "use a camera mode with the same aspect ratio"
            )
        return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)

    def _odom_delta(self, frame: Frame) -> float | None:
        previous, self._memory.last_odometry = self._memory.last_odometry, frame.odometry
        if frame.odometry is None or previous is None:
            return None
        delta = math.hypot(frame.odometry.x - previous.x, frame.odometry.y - previous.y)
        return delta if math.isfinite(delta) else None

    def _scale_hint(self, node: int, target: int) -> float | None:
        """Teach-odometry distance from the current node to ``target``: the metric scale source."""
        d = self.route.distances_m
        if len(d) == 0 or not (0 <= node < len(d) and 0 <= target < len(d)):
            return None
        gap = float(d[target] - d[node])
        return gap if math.isfinite(gap) and gap > 1e-3 else None

    def _anchor_and_target(self, belief: Belief) -> tuple[int, int]:
        """(keyframe to compare the image with, keyframe to steer to); see ``anchor_max_turn_rad``.

        The target is the subgoal, or, where the route turns before it, the first keyframe past
        the turn limit: round a corner a far target makes the robot cut the corner (it aims across
        the inside), so the target stays just beyond what the anchor still sees.
        """
        odometry = self.route.keyframe_odometry
        if not self.config.chain_through_anchor or odometry is None:
            return belief.subgoal, belief.subgoal
        if not 0 <= belief.node <= belief.subgoal < len(odometry):
            return belief.subgoal, belief.subgoal
        here = odometry[belief.node].yaw
        anchor = belief.node
        for k in range(belief.node + 1, belief.subgoal + 1):
            if abs(math.remainder(odometry[k].yaw - here, math.tau)) > self.config.anchor_max_turn_rad:
                return anchor, k
            anchor = k
        return anchor, belief.subgoal

    def _estimate_pose(self, image: np.ndarray, belief: Belief) -> PoseEstimate:
        """The subgoal's pose in the robot frame, through the anchor keyframe where there is one."""
        anchor, target = self._anchor_and_target(belief)
        self._memory.target = target
        pose = self.pose_estimator.estimate(image, anchor, self._scale_hint(belief.node, anchor))
        if anchor == target or not pose.valid or pose.pose is None:
            return pose
        odometry = self.route.keyframe_odometry
        rotation_only = pose.pose.x == 0.0 and pose.pose.y == 0.0
        if not rotation_only and pose.scale_source == ScaleSource.UNIT:
            # A unit-length step cannot be chained with metres: steer to the subgoal directly.
            self._memory.target = belief.subgoal
            hint = self._scale_hint(belief.node, belief.subgoal)
            return self.pose_estimator.estimate(image, belief.subgoal, hint)
        subgoal_pose = _along_taught(pose.pose, odometry, anchor, target)  # type: ignore[arg-type]
        source = ScaleSource.ODOMETRY if rotation_only else pose.scale_source
        return PoseEstimate(True, subgoal_pose, source, pose.inliers, pose.matches, f"via keyframe {anchor}")

    def _pursuit_point(self, pose: PoseEstimate) -> PoseEstimate:
        """The taught keyframe ``pursuit_lookahead_m`` ahead of the robot, beyond the one nearest it.

        The localizer's node can lag the robot by a keyframe or two, or run ahead of it round
        a corner (where the adaptive selector packs keyframes close), so the target it gives
        can be a few decimetres ahead, already passed, or past the corner. Steering at a
        point that close turns a small lateral offset into a large bearing and the robot
        weaves; steering straight at a point past the corner cuts the corner. Pure pursuit
        steers at the path a fixed distance ahead instead: every keyframe near the target is
        placed in the robot's frame by the taught odometry from the target's metric pose, the
        one nearest the robot is found (back as far as ``pursuit_search_back_m``), and the
        first keyframe from there on that lies the lookahead ahead is the point.
        """
        odometry = self.route.keyframe_odometry
        target = self._memory.target
        lookahead = self.config.pursuit_lookahead_m
        if (
            lookahead <= 0.0
            or odometry is None
            or target is None
            or not 0 <= target < len(odometry)
            or not pose.valid
            or pose.pose is None
            or pose.scale_source == ScaleSource.UNIT
            or (pose.pose.x == 0.0 and pose.pose.y == 0.0)
        ):
            return pose

        distances = self.route.distances_m
        nearest, nearest_range = target, math.hypot(pose.pose.x, pose.pose.y)
        k = target - 1
        while k >= 0 and distances[target] - distances[k] <= self.config.pursuit_search_back_m:
            point = _along_taught(pose.pose, odometry, target, k)
            if (reach := math.hypot(point.x, point.y)) < nearest_range:
                nearest, nearest_range = k, reach
            k -= 1
        k, point = nearest, _along_taught(pose.pose, odometry, target, nearest)
        while k + 1 < len(odometry) and (point.x < 0.0 or math.hypot(point.x, point.y) < lookahead):
            k += 1
            point = _along_taught(pose.pose, odometry, target, k)
        if k == target:
            return pose
        self._memory.target = k
        return PoseEstimate(True, point, pose.scale_source, pose.inliers, pose.matches,
                            f"{pose.reason}; pursuit point at keyframe {k}")

    def _yaw_ahead(self, belief: Belief | None) -> float:
        angles = self.route.turn_angles_rad
        if belief is None or angles is None or len(angles) == 0:
            return 0.0
        start = max(0, belief.subgoal)
        total = float(np.sum(angles[start : start + self.config.turn_lookahead_keyframes]))
        return total if math.isfinite(total) else 0.0

    def _turn_events(self, yaw_ahead: float, belief: Belief | None) -> tuple[str, ...]:
        """'turn_ahead:left|right' once per turn, re-armed when the route ahead is straight again."""
        tracking = belief is not None and belief.state == LocalizerState.TRACKING
        if tracking and abs(yaw_ahead) >= self.config.announce_turn_rad and not self._memory.turn_announced:
            self._memory.turn_announced = True
            return (f"turn_ahead:{'left' if yaw_ahead > 0 else 'right'}",)
        if abs(yaw_ahead) < 0.5 * self.config.announce_turn_rad:
            self._memory.turn_announced = False
        return ()

    def release_estop(self) -> None:
        """Clear an e-stop, and start the target track afresh.

        While the robot is e-stopped a person may lift or push it (an intervention: back onto
        the path), and its odometry does not see where it was carried, so the tracked target
        would sit where it was in the odometry frame and steer the robot to the wrong place
        until enough views had been set aside. The localizer keeps its belief: it relocalises
        from the next views by itself.
        """
        self.driver.safety.reset_estop()
        self.controller.reset()
        self.tracker.reset()
        self._memory.route_position = None

    def reset(self) -> None:
        """Start the route afresh (a new attempt): localizer, controller and per-route state."""
        reset_localizer = getattr(self.localizer, "reset", None)
        if reset_localizer is not None:
            reset_localizer()
        self.controller.reset()
        self.driver.safety.reset_route()
        self.tracker.reset()
        self._memory = _Memory()

    def _perceive_and_control(self, frame: Frame, dt: float | None, timings: dict[str, float]) -> Command:
        """Descriptor, localizer, relative pose and controller for one fresh frame."""
        memory = self._memory
        image = self._prepare(frame.image)
        memory.target = None  # set by the pose stage when it runs
        t0 = time.perf_counter()
        descriptor = self.descriptor.describe([image])[0]
        t1 = time.perf_counter()
        delta = self._odom_delta(frame)
        position = memory.route_position
        if position is not None:  # moved on by the distance driven since
            position = RoutePosition(position.distance_m + (delta or 0.0), position.sigma_m)
        memory.route_position = None
        belief = self.localizer.update(descriptor, delta, position)
        t2 = time.perf_counter()
        localizing = belief.state == LocalizerState.LOCALIZING and not self.config.move_while_localizing
        if belief.state == LocalizerState.LOST:
            pose = _no_pose("lost")
        elif localizing:
            pose = _no_pose("localizing")
        else:
            pose = self._estimate_pose(image, belief)
        if belief.state == LocalizerState.TRACKING:
            pose = self.tracker.update(pose, memory.target, frame.odometry)
            if self.config.route_position_feedback:
                memory.route_position = self.tracker.route_position(self.route.distances_m)
            pose = self._pursuit_point(pose)
        else:
            self.tracker.reset()  # a relocalised belief may point anywhere: start the track afresh
        t3 = time.perf_counter()
        memory.belief, memory.pose, memory.frame_index = belief, pose, frame.index
        memory.pose_estimated = belief.state != LocalizerState.LOST and not localizing
        memory.yaw_ahead = self._yaw_ahead(belief)
        if localizing:
            self.controller.reset()
            proposal = Command.stop("localizing")
        else:
            proposal = self.controller.command(
                pose, ControlContext(dt_s=dt, yaw_ahead_rad=memory.yaw_ahead)
            )
        t4 = time.perf_counter()
        timings.update(
            descriptor=(t1 - t0) * 1e3,
            localizer=(t2 - t1) * 1e3,
            pose=(t3 - t2) * 1e3,
            control=(t4 - t3) * 1e3,
        )
        return proposal

    def step(self, frame: Frame | None, now: float, paused: bool = False) -> StepResult:
        """Process ``frame`` (None: no fresh frame this tick) and send one command through safety.

        ``paused``: the traveller holds the robot; perception still runs, so the belief stays
        current and resuming does not start from a stale position.
        """
        t_start = time.perf_counter()
        timings = dict.fromkeys(STAGES, 0.0)
        memory = self._memory
        dt = None if memory.last_now is None else now - memory.last_now
        memory.last_now = now
        proposal = self._perceive_and_control(frame, dt, timings) if frame is not None else None
        belief, pose = memory.belief, memory.pose
        # A pose not estimated (lost, localizing) is not an invalid estimate: only count real failures.
        estimated = frame is not None and memory.pose_estimated
        inputs = SafetyInputs(
            fresh_frame=frame is not None,
            localizer_state=belief.state if belief is not None else None,
            goal_reached=bool(belief.goal_reached) if belief is not None else False,
            pose_valid=pose.valid if estimated else True,
            paused=paused,
        )
        t_safety = time.perf_counter()
        decision = self.driver.drive(proposal, inputs, now)
        t_end = time.perf_counter()
        timings["control"] += (t_end - t_safety) * 1e3  # controller + safety + send
        timings["total"] = (t_end - t_start) * 1e3
        yaw_ahead = memory.yaw_ahead
        events = decision.events + (self._turn_events(yaw_ahead, belief) if frame is not None else ())
        return StepResult(
            decision.command,
            belief,
            pose,
            timings,
            events,
            frame is not None,
            memory.frame_index,
            yaw_ahead,
            memory.target,
        )


@dataclass(frozen=True)
class RepeatSettings:
    """Every stage's settings for a repeat run; ``--set section.key=value`` edits them.

    The descriptor is not here: it is fixed by the map (name and configuration are stored
    with the route and checked by fingerprint).
    """

    controller: ControllerConfig = field(default_factory=ControllerConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)
    localizer: LocalizerConfig = field(default_factory=LocalizerConfig)
    pose: PoseConfig = field(default_factory=PoseConfig)
    tracker: TargetTrackerConfig = field(default_factory=TargetTrackerConfig)
    mount: CameraMount = field(default_factory=CameraMount)
    robot: dict[str, Any] = field(default_factory=dict)  # the chosen robot's settings


def settings_from_dict(data: dict[str, Any]) -> RepeatSettings:
    """Strict: an unknown section or key, or a wrong type, is a one-line error."""
    return dataclass_from_dict(RepeatSettings, data, where="repeat")


def load_route_map(map_path: str | Path, route: str) -> tuple[TopoMap, GlobalDescriptor]:
    """The route and the descriptor it was taught with; a mismatch is refused by fingerprint."""
    with MapStore(map_path) as store:
        topo = store.load_route(route)
    if len(topo) < 2:
        raise GuideNavError(
            f"route {route!r} in {map_path} has {len(topo)} keyframe(s); repeat needs at least 2"
        )
    descriptor = create_descriptor(topo.descriptor_name, topo.descriptor_config)
    if fingerprint(descriptor) != topo.fingerprint:
        raise MapFileError(
            f"route {route!r} was taught with a {topo.descriptor_name} configuration this installation "
            "computes differently; re-teach the route"
        )
    return topo, descriptor


def build_pipeline(
    map_path: str | Path,
    route: str,
    settings: RepeatSettings | None = None,
    robot: Robot | None = None,
    progress: bool = True,
) -> RepeatPipeline:
    """Load the route and make every stage from ``settings``; ``robot`` defaults to the null robot.

    Keyframe features are extracted here, once per map load (``pipeline.warm_features``), so
    that reaching a new subgoal never costs an extraction inside the control loop.
    """
    settings = settings or RepeatSettings()
    topo, descriptor = load_route_map(map_path, route)
    images = [k.image for k in topo.keyframes]
    height, width = images[0].shape[:2]
    intrinsics = topo.intrinsics or CameraIntrinsics.from_fov(width, height)
    localizer = Localizer(topo.descriptors, settings.localizer, topo.distances_m)
    estimator = RelativePoseEstimator(settings.pose, intrinsics, settings.mount, keyframes=images)
    _set_torch_threads(settings.pipeline.torch_threads)
    if settings.pipeline.warm_features and estimator.cache is not None:
        for index in tqdm(range(len(images)), desc="keyframe features", unit="kf", disable=not progress):
            estimator.cache.get(index)
    robot = robot if robot is not None else create_robot("null", settings.robot)
    driver = SafeDriver(robot, SafetyLayer(settings.safety))
    keyframe_odometry = tuple(k.odometry for k in topo.keyframes) if topo.has_odometry else None
    context = RouteContext(topo.distances_m, topo.turn_angles_rad(), (width, height), keyframe_odometry)
    tracker = TargetTracker(settings.tracker, keyframe_odometry)
    pipeline = RepeatPipeline(
        descriptor, localizer, estimator, Controller(settings.controller), driver, context, settings.pipeline,
        tracker,
    )
    pipeline.keyframe_images = images
    return pipeline


def _set_torch_threads(count: int) -> None:
    """Process-wide, and only if a stage already uses torch (ORB-only pipelines never import it)."""
    if count < 0:
        raise GuideNavError(f"pipeline.torch_threads must be >= 0, got {count}")
    torch = sys.modules.get("torch")
    if count > 0 and torch is not None:
        torch.set_num_threads(count)
