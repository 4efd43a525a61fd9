"""Named changes between teach and repeat: lighting, objects moved or added, pedestrians, camera.

A repeat run in the real world never sees the town exactly as it was taught. Each knob here is
one such change, named so that an evaluation can say precisely what it varied
(``--conditions evening,moved``). Lighting changes the rendered scene; object changes edit
the town's layout; camera effects are applied to the rendered image, as a real sensor would.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from guidenav.errors import GuideNavError
from guidenav.sim.world import Prop, Route, Town, car_prop, moved, without_props_near


@dataclass(frozen=True)
class Lighting:
    """Sun, ambient light, sky and haze for one time of day (MuJoCo light colours in 0..1)."""

    name: str
    sun_dir: tuple[float, float, float]
    sun_diffuse: tuple[float, float, float]
    ambient: tuple[float, float, float]
    headlight: tuple[float, float, float]
    sky_top: tuple[float, float, float]
    sky_horizon: tuple[float, float, float]
    fog_rgb: tuple[float, float, float]
    fog_start_m: float
    fog_end_m: float


LIGHTING = {
    "noon": Lighting(
        "noon",
        (-0.3, -0.2, -1.0),
        (0.75, 0.73, 0.68),
        (0.35, 0.35, 0.35),
        (0.25, 0.25, 0.25),
        (0.35, 0.55, 0.9),
        (0.75, 0.85, 0.95),
        (0.75, 0.82, 0.9),
        60.0,
        160.0,
    ),
    "evening": Lighting(
        "evening",
        (0.9, 0.4, -0.25),
        (0.65, 0.42, 0.25),
        (0.16, 0.14, 0.16),
        (0.12, 0.11, 0.12),
        (0.12, 0.12, 0.3),
        (0.85, 0.5, 0.3),
        (0.35, 0.27, 0.3),
        35.0,
        110.0,
    ),
    "overcast": Lighting(
        "overcast",
        (0.0, 0.0, -1.0),
        (0.3, 0.3, 0.32),
        (0.45, 0.45, 0.47),
        (0.2, 0.2, 0.2),
        (0.6, 0.62, 0.65),
        (0.8, 0.8, 0.82),
        (0.7, 0.7, 0.72),
        30.0,
        120.0,
    ),
}

KNOBS = (
    "noon", "evening", "overcast", "moved", "added", "pedestrians", "crossing", "exposure", "noise", "blur"
)


@dataclass(frozen=True)
class Conditions:
    """Everything that differs from the nominal world; the defaults are a clear noon."""

    lighting: str = "noon"
    move_objects: bool = False  # parked cars shifted along the curb, some gone
    add_objects: bool = False  # extra cars and bins
    pedestrians: int = 0
    crossing: int = 0  # pedestrians who walk across the robot's path, back and forth
    exposure: float = 1.0  # image gain of the camera (auto-exposure settling elsewhere)
    noise_std: float = 0.0  # sensor noise, grey levels
    motion_blur: bool = False

    @property
    def label(self) -> str:
        parts = [self.lighting]
        parts += ["moved"] * self.move_objects + ["added"] * self.add_objects
        parts += [f"pedestrians={self.pedestrians}"] * (self.pedestrians > 0)
        parts += [f"crossing={self.crossing}"] * (self.crossing > 0)
        parts += [f"exposure={self.exposure:g}"] * (self.exposure != 1.0)
        parts += [f"noise={self.noise_std:g}"] * (self.noise_std > 0) + ["blur"] * self.motion_blur
        return ",".join(parts)


def parse_conditions(text: str) -> Conditions:
    """``"evening,moved,pedestrians=6,noise=4"`` -> Conditions; unknown knobs are a one-line error."""
    cond = Conditions()
    for raw in filter(None, (t.strip() for t in text.split(","))):
        name, _, value = raw.partition("=")
        if name not in KNOBS:
            raise GuideNavError(f"unknown condition {name!r}; choose from: {', '.join(KNOBS)}")
        try:
            if name in LIGHTING:
                cond = replace(cond, lighting=name)
            elif name == "moved":
                cond = replace(cond, move_objects=True)
            elif name == "added":
                cond = replace(cond, add_objects=True)
            elif name == "pedestrians":
                cond = replace(cond, pedestrians=int(value or 6))
            elif name == "crossing":
                cond = replace(cond, crossing=int(value or 8))
            elif name == "exposure":
                cond = replace(cond, exposure=float(value or 0.6))
            elif name == "noise":
                cond = replace(cond, noise_std=float(value or 4.0))
            else:
                cond = replace(cond, motion_blur=True)
        except ValueError as exc:
            raise GuideNavError(f"condition {raw!r}: expected a number after '='") from exc
    if cond.pedestrians < 0 or cond.crossing < 0 or cond.exposure <= 0 or cond.noise_std < 0:
        raise GuideNavError(f"conditions out of range: {text!r}")
    return cond


def lighting_of(cond: Conditions) -> Lighting:
    return LIGHTING[cond.lighting]


def change_objects(town: Town, route: Route, cond: Conditions, seed: int, clearance_m: float) -> Town:
    """The town as the repeat run finds it: cars moved or gone, new cars and bins.

    Changes never block the walking corridor (``clearance_m`` around the route), because a
    person choosing where to take a guide robot would not pick a blocked sidewalk either.
    """
    if not (cond.move_objects or cond.add_objects):
        return town
    rng = np.random.default_rng(seed)
    cfg = town.config
    props: list[Prop] = []
    for p in town.props:
        if cond.move_objects and p.kind == "car":
            u = rng.random()
            if u < 0.25:
                continue  # drove away
            if u < 0.75:
                shift = float(rng.choice([-1, 1]) * rng.uniform(1.5, 5.0))
                p = moved(p, shift, 0.0) if p.hx > p.hy else moved(p, 0.0, shift)
        if cond.move_objects and p.kind in ("bin", "bench") and rng.random() < 0.5:
            p = moved(p, *(rng.uniform(-0.6, 0.6, 2)))
        props.append(p)
    if cond.add_objects:
        pts = route.sample(6.0)
        for k in rng.choice(len(pts), size=max(1, len(pts) // 3), replace=False):
            x, y = pts[k]
            near_street_y = round(y / cfg.pitch_m) * cfg.pitch_m
            near_street_x = round(x / cfg.pitch_m) * cfg.pitch_m
            along_x = abs(y - near_street_y) < abs(x - near_street_x)  # walking along a street parallel to x
            if along_x:
                sign = np.sign(y - near_street_y) or 1.0
                bin_xy = (x + rng.uniform(-1, 1), near_street_y + sign * (cfg.road_half_m + 0.45))
                if rng.random() < 0.5:
                    props.append(car_prop(0, near_street_y + sign * (cfg.road_half_m - 1.1), x, rng))
            else:
                sign = np.sign(x - near_street_x) or 1.0
                bin_xy = (near_street_x + sign * (cfg.road_half_m + 0.45), y + rng.uniform(-1, 1))
                if rng.random() < 0.5:
                    props.append(car_prop(1, near_street_x + sign * (cfg.road_half_m - 1.1), y, rng))
            props.append(
                Prop("bin", float(bin_xy[0]), float(bin_xy[1]), 0.3, 0.3, 1.0, (0.2, 0.2, 0.55, 1.0))
            )
    return without_props_near(town.with_props(tuple(props)), route, ("car", "bin", "bench"), clearance_m)


@dataclass(frozen=True)
class CameraEffects:
    """What the sensor adds after the scene is lit: gain, noise and motion blur from turning."""

    exposure: float = 1.0
    noise_std: float = 0.0
    motion_blur: bool = False
    exposure_time_s: float = 0.02

    @staticmethod
    def of(cond: Conditions) -> CameraEffects:
        return CameraEffects(cond.exposure, cond.noise_std, cond.motion_blur)

    def apply(self, image: np.ndarray, yaw_rate: float, fx: float, rng: np.random.Generator) -> np.ndarray:
        if self.exposure == 1.0 and self.noise_std == 0.0 and not self.motion_blur:
            return image
        img = image.astype(np.float32)
        if self.motion_blur:
            # Yaw rate sweeps the image sideways by fx * w * t pixels during the exposure.
            length = int(round(abs(yaw_rate) * fx * self.exposure_time_s))
            if length >= 2:
                kernel = np.full((1, length), 1.0 / length, np.float32)
                img = cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_REFLECT)
        img *= self.exposure
        if self.noise_std > 0:
            img += rng.normal(0.0, self.noise_std, img.shape).astype(np.float32)
        return np.clip(img, 0, 255).astype(np.uint8)
