"""Repeat images made worse at the simulator's levels, for the real-image evaluations' curves.

The simulator's harsh and low-light condition sets degrade the repeat camera; ``eval heading``
and ``eval route-frame`` ask whether real images say the same. Each level here is applied to
the query (repeat) images only, never to the taught ones, through the simulator's own code:

- ``noise=S``: additive Gaussian noise of S grey levels (``sim.conditions.CameraEffects``, the
  ``noise`` knob; ``harsh`` has 4);
- ``exposure=G``: the image scaled by G, a darker frame (``CameraEffects``, the ``exposure``
  knob; ``harsh`` has 0.6);
- ``motionblur=PX``: a line blur of PX pixels on the simulator's 320-px, 70-degree frame
  (``sim.sensor.smear``), vertical: on a straight walk the gait's pitch is what moves the image
  centre. PX is turned into this image's pixels through the focal lengths (the same angle swept
  while the shutter is open). The simulator's walk at the controller's 0.8 m/s with
  ``gait,motionblur`` blurs 0.9 px at its 95th percentile in daylight (10 ms shutter), 2.8 px
  with the 30 ms shutter of dusk and night, 7.0 px at most (a step jolt), as measured by
  ``experiments/sim_sensor_levels.py``;
- ``dusk``, ``night``: the scene darkened until the simulator's camera (``sim.sensor.Sensor``
  with its default settings, auto-exposure and shot noise on) takes the total exposure it takes
  there, 5.3x at dusk and 13.6x at night (the same script): it lengthens the exposure to its
  30 ms ceiling and raises the gain for the rest (1.8x, 4.5x), and the photon and read noise rise
  with it. The darkened scene stays in floating point: the sensor's gain is analogue, before
  its quantisation;
- levels join with ``+`` (``harsh`` is ``exposure=0.6+noise=4+motionblur=0.9``, the harsh set's
  camera) and apply in the simulator's order: exposure and noise, the blur, then the sensor.

The noise is seeded per image and level, so a run is repeatable.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from guidenav.errors import GuideNavError
from guidenav.sim.conditions import CameraEffects
from guidenav.sim.render import CameraConfig
from guidenav.sim.sensor import CameraPose, Sensor, SensorConfig, SensorModel, smear

SEED = 0
SIM_FX = CameraConfig().intrinsics().fx  # the simulator's camera, in pixels
# the simulator's levels (docstring): blur on its frame, total exposure of its camera
DAYLIGHT_BLUR_PX = 0.9
LOW_LIGHT_EXPOSURE = {"dusk": 5.3, "night": 13.6}
HARSH = "exposure=0.6+noise=4+motionblur=0.9"
# the curves: each knob at the simulator's level and beyond, the harsh camera last
DEFAULT_LEVELS = (
    "none,noise=4,noise=8,noise=16,motionblur=0.9,motionblur=2.8,motionblur=7,"
    "exposure=0.6,exposure=0.3,dusk,night,harsh"
)
_DEFAULTS = {"noise": 4.0, "exposure": 0.6, "motionblur": DAYLIGHT_BLUR_PX}
_RANGES = {"noise": (0.0, 64.0), "exposure": (0.01, 4.0), "motionblur": (0.0, 40.0)}


@dataclass(frozen=True)
class Degradation:
    """One level: what is done to a query image (all off is the undegraded row, ``none``)."""

    name: str
    exposure: float = 1.0
    noise_std: float = 0.0  # grey levels
    blur_px: float = 0.0  # on the simulator's frame
    low_light: str = ""  # "dusk" or "night": the sensor's exposure there

    @property
    def is_none(self) -> bool:
        return self.exposure == 1.0 and self.noise_std == 0.0 and self.blur_px == 0.0 and not self.low_light


NONE = Degradation("none")


def _knob(level: Degradation, text: str, whole: str) -> Degradation:
    name, _, raw = text.partition("=")
    name = name.strip()
    if name == "harsh" and not raw:
        for part in HARSH.split("+"):
            level = _knob(level, part, whole)
        return level
    if name in LOW_LIGHT_EXPOSURE and not raw:
        if level.low_light:
            raise GuideNavError(f"--degrade {whole!r}: one of dusk and night per level")
        return Degradation(level.name, level.exposure, level.noise_std, level.blur_px, name)
    if name not in _DEFAULTS:
        known = ", ".join([*_DEFAULTS, *LOW_LIGHT_EXPOSURE, "harsh", "none"])
        raise GuideNavError(f"--degrade {whole!r}: unknown knob {name!r} (known: {known})")
    try:
        value = float(raw) if raw else _DEFAULTS[name]
    except ValueError:
        raise GuideNavError(f"--degrade {whole!r}: {name} takes a number, got {raw!r}") from None
    low, high = _RANGES[name]
    if not low < value <= high:
        raise GuideNavError(f"--degrade {whole!r}: {name} must be in ({low:g}, {high:g}], got {value:g}")
    if name == "noise":
        return Degradation(level.name, level.exposure, value, level.blur_px, level.low_light)
    if name == "exposure":
        return Degradation(level.name, value, level.noise_std, level.blur_px, level.low_light)
    return Degradation(level.name, level.exposure, level.noise_std, value, level.low_light)


def parse_degradations(text: str) -> list[Degradation]:
    """``"none,noise=4,dusk+motionblur=2.8"`` -> levels, ``none`` first (added when absent)."""
    levels = [NONE]
    for raw in text.split(","):
        whole = raw.strip()
        if not whole:
            raise GuideNavError(f"--degrade {text!r}: an empty level")
        if whole == "none":
            continue
        level = Degradation(whole)
        for part in whole.split("+"):
            level = _knob(level, part, whole)
        if any(seen.name == level.name for seen in levels):
            raise GuideNavError(f"--degrade {text!r}: {whole!r} twice")
        levels.append(level)
    return levels


def fx_like_simulator(width: int) -> float:
    """The focal length (px) of an image ``width`` wide with the simulator's field of view, for
    images that come without intrinsics: the blur then spans the same share of the width."""
    return SIM_FX * width / CameraConfig().width


def image_seed(level: Degradation, key: str) -> int:
    """A seed per image and level (``key`` names the image), the same in every run."""
    return zlib.crc32(f"{SEED}/{level.name}/{key}".encode())


def degrade(image: np.ndarray, level: Degradation, fx: float, key: str) -> np.ndarray:
    """``image`` (uint8 RGB) as the simulator's camera would give it at ``level``.

    ``fx`` is this image's focal length in pixels (for the blur's length); ``key`` names the
    image for its noise seed.
    """
    if level.is_none:
        return image
    seed = image_seed(level, key)
    rng = np.random.default_rng(seed)
    out = CameraEffects(level.exposure, level.noise_std).apply(image, 0.0, fx, rng)
    img = out.astype(np.float32)
    if level.blur_px > 0:
        scale = fx / SIM_FX
        img = smear(img, np.array([0.0, level.blur_px * scale]), SensorConfig().max_blur_px * scale)
    if level.low_light:
        img = _low_light(img, LOW_LIGHT_EXPOSURE[level.low_light], fx, seed)
    return np.clip(img, 0, 255).astype(np.uint8)


def _low_light(image: np.ndarray, exposure: float, fx: float, seed: int) -> np.ndarray:
    """The scene dark enough that the simulator's sensor meters ``exposure``, then captured."""
    config = SensorConfig()
    # the sensor meters mean + 0.5 grey levels against its target
    level = config.target_level / exposure - 0.5
    scene = image * np.float32(level / max(float(image.mean()), 1.0))
    sensor = Sensor(SensorModel(auto_exposure=True, shot_noise=True), config, fx, seed)
    return sensor.capture(scene, CameraPose(np.zeros(3), np.eye(3)), 0.0).astype(np.float32)
