"""Offscreen rendering of the robot's camera at a given true pose.

MuJoCo renders on the CPU through EGL (Mesa) here. Shadows are off unless the ``shadows``
condition asks for them: they cost frame rate (``docs/SIM_CONDITIONS.md`` has the figures).

One frame: the gait's offset (``sim.gait``) is added to the mount pose, the street lamps
nearest the view are placed (``sim.lighting``), MuJoCo renders, the old image effects
(``exposure``, ``noise``, ``blur``: ``conditions.CameraEffects``) apply, and then the sensor
(``sim.sensor``: auto-exposure, shot noise, the blur of the camera's motion, JPEG).

The time-dependent parts (gait amplitude against speed, motion blur over the shutter time,
auto-exposure's lag) need each frame's time: callers pass ``time_s``; without it a frame is
taken to follow the last by ``frame_interval_s``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

from guidenav.errors import GuideNavError  # noqa: E402
from guidenav.extras import load  # noqa: E402
from guidenav.sim.conditions import CameraEffects, Conditions, lighting_of  # noqa: E402
from guidenav.sim.gait import CameraOffset, Gait, GaitConfig  # noqa: E402
from guidenav.sim.lighting import LampConfig, StreetLamps  # noqa: E402
from guidenav.sim.mjcf import build_model  # noqa: E402
from guidenav.sim.sensor import CameraPose, Sensor, SensorConfig, SensorModel  # noqa: E402
from guidenav.sim.weather import Weather, with_fog  # noqa: E402
from guidenav.sim.world import Town  # noqa: E402
from guidenav.types import CameraIntrinsics  # noqa: E402


@dataclass(frozen=True)
class CameraConfig:
    width: int = 320
    height: int = 240
    hfov_deg: float = 70.0
    height_m: float = 0.4  # above the ground
    pitch_deg: float = 0.0  # positive looks down
    depth: bool = False  # also render depth (as a RealSense gives it), for the path-blocked stop
    # how a walking robot moves the camera (the ``gait`` condition scales it) and what its
    # sensor makes of the light (``shot``, ``autoexposure``, ``motionblur``): ``sim eval
    # --sim-set camera.gait.pitch_deg=2.5`` changes them
    gait: GaitConfig = field(default_factory=GaitConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)

    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics.from_fov(self.width, self.height, self.hfov_deg)


class TownRenderer:
    """Renders one town under one set of conditions; reuse it for every frame of a run."""

    def __init__(
        self,
        town: Town,
        conditions: Conditions,
        camera: CameraConfig,
        seed: int = 0,
        *,
        lamps: LampConfig | None = None,
        frame_interval_s: float = 0.1,
    ) -> None:
        self.camera = camera
        self.effects = CameraEffects.of(conditions)
        lighting = lighting_of(conditions)
        if conditions.fog_m > 0:
            lighting = with_fog(lighting, conditions.fog_m)
        lamps = (lamps or LampConfig()) if any(lighting.lamp_diffuse) else None
        # imported here, not with the module: a robot without the [sim] extra reads CameraConfig
        self._mujoco = mujoco = load("mujoco", "sim")  # after MUJOCO_GL is set: it picks the GL backend
        try:
            self.model = build_model(
                town,
                lighting,
                hfov_deg=camera.hfov_deg,
                width=camera.width,
                height=camera.height,
                # along the route, then across it (those who yield, then those who do not)
                pedestrians=conditions.pedestrians + conditions.crossing + conditions.nonyielding,
                weather=Weather(conditions.season, conditions.wet),
                lamps=lamps,
                shadows=conditions.shadows,
            )
            self.data = mujoco.MjData(self.model)
            self._renderer = mujoco.Renderer(self.model, camera.height, camera.width)
        except mujoco.FatalError as exc:  # no GL: say what to install instead of a C-level trace
            raise GuideNavError(
                f"MuJoCo offscreen rendering failed ({exc}); set MUJOCO_GL=egl or osmesa "
                "and install the Mesa EGL/OSMesa libraries (make install does)"
            ) from exc
        scene = self._renderer.scene
        scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = conditions.shadows
        scene.flags[mujoco.mjtRndFlag.mjRND_FOG] = True
        scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = True
        self._rig = self.model.body("rig").mocapid[0]
        count = conditions.pedestrians + conditions.crossing + conditions.nonyielding
        self._peds = [self.model.body(f"ped{k}").mocapid[0] for k in range(count)]
        self._rng = np.random.default_rng(seed)
        self._fx = camera.intrinsics().fx
        self._eye = self.model.camera("eye").id
        self._lamps = StreetLamps(town, self.model, lamps) if lamps is not None else None
        gait = camera.gait.with_scale(conditions.gait)
        self._gait = Gait(gait, seed) if conditions.gait > 0 else None
        c = conditions
        model = SensorModel(c.auto_exposure, c.shot_noise, c.pose_blur, c.jpeg_quality)
        self.sensor = Sensor(model, camera.sensor, self._fx, seed)
        self._frame_interval_s = frame_interval_s
        self._time_s = -frame_interval_s

    def render(
        self,
        x: float,
        y: float,
        yaw: float,
        *,
        yaw_rate: float = 0.0,
        pedestrians: np.ndarray | None = None,
        time_s: float | None = None,
    ) -> np.ndarray:
        """RGB uint8 (H, W, 3) seen from a robot at (x, y, yaw); pedestrians as (P, 2) positions."""
        self._time_s = self._time_s + self._frame_interval_s if time_s is None else time_s
        offset = self._gait.offset(x, y, self._time_s) if self._gait is not None else CameraOffset()
        self.data.mocap_pos[self._rig] = (x, y, self.camera.height_m + offset.dz_m)
        pitch = math.radians(self.camera.pitch_deg) + offset.pitch_rad
        roll = offset.roll_rad
        # yaw about z, then pitch down about the body's y axis, then roll about its x (forward) axis
        qz = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        qy = np.array([math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0])
        qx = np.array([math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0])
        qzy, q = np.empty(4), np.empty(4)
        self._mujoco.mju_mulQuat(qzy, qz, qy)
        self._mujoco.mju_mulQuat(q, qzy, qx)
        self.data.mocap_quat[self._rig] = q
        if self._lamps is not None:
            self._lamps.place(self.data, x, y, yaw)
        if pedestrians is not None:
            for mid, (px, py) in zip(self._peds, pedestrians, strict=False):
                self.data.mocap_pos[mid] = (px, py, 0.0)
        self._mujoco.mj_forward(self.model, self.data)
        self._renderer.update_scene(self.data, camera="eye")
        image = self.effects.apply(self._renderer.render(), yaw_rate, self._fx, self._rng)
        eye = self._eye
        pose = CameraPose(self.data.cam_xpos[eye].copy(), self.data.cam_xmat[eye].reshape(3, 3).copy())
        return self.sensor.capture(image, pose, self._time_s)

    def render_depth(self) -> np.ndarray:
        """Depth (m along the optical axis, float32 (H, W)) of the scene the last ``render`` drew."""
        self._renderer.enable_depth_rendering()
        try:
            self._renderer.update_scene(self.data, camera="eye")
            return np.asarray(self._renderer.render(), np.float32)
        finally:
            self._renderer.disable_depth_rendering()

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> TownRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
