"""The settings of teach's metric structure (``--set structure.KEY=V``), apart from the builder
so that the keyframe pairing and the builder share them without importing each other."""

from __future__ import annotations

from dataclasses import dataclass

from guidenav.config import Choice, check_ranges, choice, setting
from guidenav.errors import GuideNavError
from guidenav.mounting import CameraMount
from guidenav.perception.features import EXTRACTORS

# Where a taught route's metres came from, as the map records it (not the repeat's pose_solvers.SCALE_SOURCES)
ROUTE_SCALE_SOURCES = ("odometry", "ground_plane", "none")


@dataclass(frozen=True)
class StructureConfig:
    """How teach builds the metric points and refined poses of a route (``--set structure.KEY=V``)."""

    enabled: bool = True
    # Local features: the extractor repeat matches with (relative_pose.PoseConfig), so the stored
    # descriptors are the ones a live frame's XFeat features are compared to.
    extractor: Choice = choice(EXTRACTORS, "xfeat", max_keypoints=1024)
    min_similarity: float = setting(0.82, ge=-1, le=1)  # mutual-NN cosine floor, as repeat's matcher
    # the camera mount (mounting.CameraMount)
    camera_height_m: float = setting(0.4, gt=0, le=3)
    camera_pitch_deg: float = setting(0.0, ge=-90, le=90)
    # Which keyframes are paired: 0.7-4 m apart along the route (by index without odometry).
    min_pair_m: float = setting(0.7, ge=0, le=50)
    max_pair_m: float = setting(4.0, gt=0, le=50)
    # beyond the next two: on the simulator 2 did as well as 4
    max_pairs_per_keyframe: int = setting(2, ge=0, le=50)
    max_pair_gap: int = setting(5, ge=1, le=100)  # keyframes apart, when the route has no odometry distances
    max_epipolar_px: float = setting(1.0, gt=0, le=50)
    # 1000 found the same inliers on the simulator at 3x the time
    ransac_iterations: int = setting(250, ge=1, le=1_000_000)
    min_pair_inliers: int = setting(20, ge=0, le=1_000_000)  # the extractors' keypoint cap
    max_pair_rotation_deg: float = setting(60.0, gt=0, le=180)
    # a ground robot's pair that tips further is a wrong model
    max_pair_tilt_deg: float = setting(5.0, gt=0, le=180)
    # the step direction must be near the ground plane
    max_step_elevation_deg: float = setting(12.0, ge=0, le=90)
    # median inlier parallax below which the direction is unused
    min_direction_parallax_deg: float = setting(0.5, ge=0, le=90)
    # The points that are kept.
    max_reprojection_px: float = setting(1.5, gt=0, le=50)
    # keyframes a point is seen in (within max_reprojection_px in each)
    min_views: int = setting(2, ge=2, le=1000)
    min_triangulation_deg: float = setting(1.5, ge=0, le=90)
    min_depth_m: float = setting(0.3, ge=0, le=1000)
    max_depth_m: float = setting(40.0, gt=0, le=1000)  # walking baselines see no further
    # Depth uncertainty along the keyframe's ray, relative to the distance, for 1 pixel_sigma of
    # keypoint noise (from the point's covariance): points beyond it say little about metres.
    max_depth_sigma_frac: float = setting(0.15, gt=0, le=10)
    # Per keyframe, the best known first: the map-size budget. Fewer start to cost PnP accuracy
    # on held-out frames; few keyframes have more.
    max_points: int = setting(96, ge=1, le=100_000)
    # Pose graph and bundle adjustment: sigmas of the measurements (1-sigma).
    # one essential matrix (the pose graph only; the BA uses pixels)
    visual_yaw_sigma_deg: float = setting(0.3, gt=0, le=180)
    visual_direction_sigma_deg: float = setting(2.0, gt=0, le=180)
    # The odometry's step lengths: the only metric source. Step to step, not the absolute scale:
    # a scale bias common to the run shifts every step alike and no camera can see it. Vision's
    # own hold on the ratio of step lengths is weak (forward motion), so these are tight.
    odom_length_sigma_frac: float = setting(0.01, ge=0, le=1)
    odom_length_sigma_m: float = setting(0.005, gt=0, le=10)
    # The odometry's step direction less half its yaw change (see arc_terms): its yaw drift
    # cancels there, so this is tight; a legged base's side-steps are what it allows for.
    odom_direction_sigma_deg: float = setting(0.5, gt=0, le=180)
    odom_yaw_sigma_deg: float = setting(1.0, gt=0, le=180)
    odom_yaw_sigma_deg_per_m: float = setting(1.0, ge=0, le=180)
    # A pull of every path pose towards its teach odometry pose; 0 (the default): only the first
    # keyframe is pinned to its odometry pose and the rest follow the refined chain. Any global
    # pull re-imports the odometry's yaw drift (0.6 deg/m in the simulator: tens of metres over a
    # route), and it snapped single weakly-seen turn steps by 25 deg on the demo route.
    anchor_sigma_m: float = setting(0.0, ge=0, le=1000)
    anchor_sigma_deg: float = setting(10.0, gt=0, le=180)
    # A visual pair that disagrees with the teach odometry by more than this is a wrong model
    # (repeated texture, a degenerate scene), not a correction: the odometry's yaw drifts by
    # about half a degree per metre, far less than these gates.
    gate_yaw_deg: float = setting(2.0, ge=0, le=180)
    gate_yaw_deg_per_m: float = setting(1.5, ge=0, le=180)
    gate_direction_deg: float = setting(10.0, ge=0, le=180)
    ground_length_sigma_frac: float = setting(0.05, ge=0, le=1)  # step lengths from the floor scale, smoothed
    # Without odometry, the floor: per keyframe, the points below the horizon near it (its own and
    # those of ground_window neighbours each side) give the floor's depth below the camera.
    ground_window: int = setting(3, ge=0, le=100)
    ground_min_points: int = setting(15, ge=3, le=100_000)
    # of the points below the horizon, on the floor band
    ground_min_fraction: float = setting(0.3, ge=0, le=1)
    ground_min_depression_deg: float = setting(5.0, ge=0, le=90)
    ground_max_height_sigma_frac: float = setting(0.05, gt=0, le=1)
    # of the keyframes that must see the floor, else no scale
    min_ground_frac: float = setting(0.3, ge=0, le=1)
    pixel_sigma: float = setting(1.0, gt=0, le=50)
    # robust loss: residuals beyond this many sigmas count linearly
    huber_sigmas: float = setting(2.0, gt=0, le=100)
    iterations: int = setting(20, ge=0, le=1000)
    # each keyframe's body tilt (pitch, roll) solved in the bundle adjustment under this prior
    # (deg; 0: the camera held level, as on wheels). A walking robot's camera pitches and rolls
    # by degrees with each step: points triangulated as if level lie off by the tilt (2 deg is
    # 0.35 m at 10 m) and fail the reprojection gates. As repeat's measurement.pnp.tilt_sigma_deg
    tilt_sigma_deg: float = setting(2.0, ge=0, le=20)

    def __post_init__(self) -> None:
        check_ranges(self, "structure")
        if self.min_pair_m > self.max_pair_m:
            raise GuideNavError("structure.min_pair_m must not exceed max_pair_m")
        if self.min_depth_m >= self.max_depth_m:
            raise GuideNavError("structure.min_depth_m must be below max_depth_m")


def mount_of(config: StructureConfig) -> CameraMount:
    return CameraMount(height_m=config.camera_height_m, pitch_deg=config.camera_pitch_deg)
