"""Building the repeat stage, apart from running it: the settings, the route from the map, and
every step made from them (``build_pipeline``)."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from guidenav.config import Choice, choice, dataclass_from_dict
from guidenav.control.controller import Controller, ControllerConfig
from guidenav.control.path_blocked import PathCheck
from guidenav.control.path_follower import PathFollower, PathFollowerConfig
from guidenav.control.safe_driver import SafeDriver
from guidenav.control.safety import SafetyConfig, SafetyLayer
from guidenav.control.speed_profile import SpeedProfileConfig
from guidenav.errors import GuideNavError, MapFileError
from guidenav.localization.coarse.localizer import Localizer, LocalizerConfig
from guidenav.localization.fine.fine_localizer import FineLocalizer
from guidenav.localization.fine.route_frame import RouteFrameConfig, RouteFrameEstimator
from guidenav.localization.fine.route_measurement import MeasurementConfig, RouteMeasurer
from guidenav.localization.fine.taught_path import TaughtPath
from guidenav.mapping.store import MapStore
from guidenav.mapping.structure import described_by
from guidenav.mapping.topomap import TopoMap
from guidenav.mounting import CameraMount
from guidenav.perception.descriptors import GlobalDescriptor, create_descriptor
from guidenav.perception.descriptors.base import fingerprint
from guidenav.perception.relative_pose import PoseConfig, RelativePoseEstimator, create_pose_stage
from guidenav.progress import progress_bar
from guidenav.repeat.config import PipelineConfig
from guidenav.repeat.parts import RouteContext, RouteNavigation
from guidenav.repeat.pipeline import RepeatPipeline
from guidenav.robots import ROBOTS, Robot
from guidenav.sources import FrameLimits
from guidenav.traveller.cues import CueConfig, LandmarkCues, route_landmarks
from guidenav.traveller.stops import LandmarkStops, StopConfig, stop_points
from guidenav.types import CameraIntrinsics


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
    route_frame: RouteFrameConfig = field(default_factory=RouteFrameConfig)
    measurement: MeasurementConfig = field(default_factory=MeasurementConfig)
    follower: PathFollowerConfig = field(default_factory=PathFollowerConfig)
    mount: CameraMount = field(default_factory=CameraMount)
    cues: CueConfig = field(default_factory=CueConfig)
    speed: SpeedProfileConfig = field(default_factory=SpeedProfileConfig)
    stops: StopConfig = field(default_factory=StopConfig)
    frames: FrameLimits = field(default_factory=FrameLimits)  # checked in each frame's header
    robot: Choice = choice(ROBOTS, "null")  # ``repeat --robot NAME`` is robot.name=NAME


def settings_from_dict(data: dict[str, Any]) -> RepeatSettings:
    """Strict: an unknown section or key, or a wrong type, is a one-line error."""
    return dataclass_from_dict(RepeatSettings, data, where="repeat")


def load_route_map(map_path: str | Path, route: str) -> tuple[TopoMap, GlobalDescriptor]:
    """The route and the descriptor it was taught with; a mismatch is refused by fingerprint."""
    with MapStore(map_path) as store:
        topo = store.load_route(route, repeatable=True)  # what `map check` passes, no less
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
    allow_incomplete: bool = False,
) -> RepeatPipeline:
    """Load the route and make every stage from ``settings``; ``robot`` defaults to the null robot.

    Keyframe features are extracted here, once per map load (``pipeline.warm_features``), so
    that reaching a new subgoal never costs an extraction inside the control loop. An
    incomplete route (its teach was interrupted) ends where the teach stopped, not at the
    destination, and has no 3D points: it is refused unless ``allow_incomplete``.
    """
    settings = settings or RepeatSettings()
    topo, descriptor = load_route_map(map_path, route)
    if not topo.complete and not allow_incomplete:
        raise MapFileError(
            f"route {route!r} in {map_path} is incomplete (its teach was interrupted after "
            f"{len(topo)} keyframes, so it ends short of the destination); teach it again, "
            "or repeat it anyway with --allow-incomplete"
        )
    images = [k.image for k in topo.keyframes]
    height, width = images[0].shape[:2]
    intrinsics = topo.intrinsics or CameraIntrinsics.from_fov(width, height)
    localizer = Localizer(topo.descriptors, settings.localizer, topo.distances_m)
    estimator = RelativePoseEstimator(settings.pose, intrinsics, settings.mount, keyframes=images)
    pose_stage = create_pose_stage(settings.pose, intrinsics, settings.mount, images, estimator)
    _set_torch_threads(settings.pipeline.torch_threads)
    if settings.pipeline.warm_features and estimator.cache is not None:
        warming = progress_bar(range(len(images)), desc="keyframe features", unit="kf", disable=not progress)
        for index in warming:
            estimator.cache.get(index)
    robot = robot if robot is not None else ROBOTS.build(settings.robot)
    driver = SafeDriver(robot, SafetyLayer(settings.safety, settings.speed))
    context = RouteContext(topo.distances_m, topo.turn_angles_rad(), (width, height), topo.complete)
    navigation = _route_navigation(topo, settings, estimator, intrinsics)
    cues = stops = None
    if navigation is not None:
        landmarks = route_landmarks(topo.keyframes, navigation.path, settings.cues)
        cues = LandmarkCues(landmarks, settings.cues)
        stops = LandmarkStops(stop_points(landmarks, settings.stops), settings.stops)
    return RepeatPipeline(
        descriptor,
        localizer,
        pose_stage,
        Controller(settings.controller),
        driver,
        context,
        settings.pipeline,
        navigation,
        cues,
        stops,
        PathCheck(settings.safety.path, intrinsics, settings.mount),
        images,
    )


def taught_path_poses(topo: TopoMap) -> np.ndarray | None:
    """(N, 3) keyframe poses of the taught path: refined at teach time, else the teach odometry."""
    if all(k.path_pose is not None for k in topo.keyframes):
        return np.array([(k.path_pose.x, k.path_pose.y, k.path_pose.yaw) for k in topo.keyframes])  # type: ignore[union-attr]
    if topo.has_odometry:
        return np.array([(k.odometry.x, k.odometry.y, k.odometry.yaw) for k in topo.keyframes])  # type: ignore[union-attr]
    return None


def _route_navigation(
    topo: TopoMap, settings: RepeatSettings, estimator: RelativePoseEstimator, intrinsics: CameraIntrinsics
) -> RouteNavigation | None:
    """The metric stages, where the route has a taught path to localize on; None where it has not."""
    poses = taught_path_poses(topo)
    if poses is None or estimator.cache is None:
        return None
    path = TaughtPath(poses)
    points = [k.points for k in topo.keyframes]
    built_with = topo.structure.get("extractor")
    if built_with is not None and any(p is not None for p in points):
        wanted = described_by(settings.pose.extractor)
        stored = {"extractor": built_with, "extractor_config": topo.structure.get("extractor_config")}
        if stored["extractor_config"] is None:  # an older map recorded only the name
            stored["extractor_config"] = wanted["extractor_config"]
        if stored != wanted:
            raise GuideNavError(
                f"route {topo.route!r} has 3D points described by {built_with} "
                f"{stored['extractor_config']}, but repeat is set to "
                f"pose.extractor={settings.pose.extractor}; use the same local features or re-teach the route"
            )
    measurer = RouteMeasurer(
        settings.measurement,
        path,
        points,
        intrinsics,
        settings.mount,
        estimator.matcher,
        estimator.cache,
        two_view=estimator,
    )
    fine = FineLocalizer(RouteFrameEstimator(path, settings.route_frame), measurer)
    return RouteNavigation(
        estimator.extractor, fine, PathFollower(path, settings.follower, settings.controller, settings.speed)
    )


def _set_torch_threads(count: int) -> None:
    """Process-wide, and only if a stage already uses torch (ORB-only pipelines never import it)."""
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(count)
