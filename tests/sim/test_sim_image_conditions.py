"""Each image-side condition knob changes the frame the way it is meant to (none is a no-op)."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from guidenav.errors import GuideNavError
from guidenav.eval.closed_loop.scenario import simulator_settings
from guidenav.sim.conditions import LIGHTING, Conditions, parse_conditions
from guidenav.sim.gait import Gait, GaitConfig
from guidenav.sim.lighting import lamp_positions
from guidenav.sim.mjcf import build_model
from guidenav.sim.render import CameraConfig, TownRenderer
from guidenav.sim.sensor import CameraPose, Sensor, SensorConfig, SensorModel
from guidenav.sim.weather import Weather
from guidenav.sim.world import TownConfig, generate_town

SMALL = TownConfig(blocks=4, block_m=12.0)  # the small town of test_sim_world


@pytest.fixture(scope="module")
def town():
    return generate_town(SMALL)


def _sidewalk_y(town) -> float:
    """Where routes walk beside the street y = pitch (looking along +x: the block's sidewalk)."""
    return town.config.pitch_m + town.config.walk_offset_m


def _frames(town, conditions: Conditions, poses, camera: CameraConfig | None = None) -> list[np.ndarray]:
    with TownRenderer(town, conditions, camera or CameraConfig(), seed=5) as renderer:
        return [renderer.render(x, y, yaw, time_s=0.1 * k) for k, (x, y, yaw) in enumerate(poses)]


def _one(town, text: str, x: float = 3.0) -> np.ndarray:
    return _frames(town, parse_conditions(text), [(x, _sidewalk_y(town), 0.0)])[0].astype(np.float32)


def test_new_knobs_parse_and_label_round_trip():
    for text in ("night", "dusk,fog=25", "gait=1.5,wet,snow", "leaves,shadows", "sensor=60", "jpeg,shot"):
        cond = parse_conditions(text)
        assert parse_conditions(cond.label) == cond
    assert parse_conditions("night").auto_exposure and parse_conditions("night").shot_noise
    assert parse_conditions("noon") == Conditions()  # every new knob is off unless named
    for bad in ("fog=1", "gait=-1", "evening,tornado", "jpeg=101", "fog=x"):
        with pytest.raises(GuideNavError):
            parse_conditions(bad)


def _before(town, lamp) -> tuple[float, float, float]:
    """5 m before a lamp on its sidewalk, 1.5 m from it towards the houses, looking along the street."""
    x, y, _ = lamp
    pitch = town.config.pitch_m
    off_x, off_y = x - round(x / pitch) * pitch, y - round(y / pitch) * pitch
    if abs(off_y) < abs(off_x):  # on a street along x
        return (x - 5.0, y + math.copysign(1.5, off_y), 0.0)
    return (x + math.copysign(1.5, off_x), y - 5.0, math.pi / 2)


def test_night_is_dark_and_its_lamps_light_pools(town, monkeypatch):
    dark = replace(parse_conditions("night"), auto_exposure=False, shot_noise=False)
    centre = np.array([town.extent_m / 2] * 2)
    lamps = lamp_positions(town)
    towards_lamp = [_before(town, lamps[np.argmin(np.hypot(*(lamps[:, :2] - centre).T))])]
    lit = _frames(town, dark, towards_lamp)[0].astype(np.float32)
    monkeypatch.setitem(LIGHTING, "night", replace(LIGHTING["night"], lamp_diffuse=(0.0, 0.0, 0.0)))
    unlit = _frames(town, dark, towards_lamp)[0].astype(np.float32)
    assert unlit.mean() < 0.15 * _frames(town, Conditions(), towards_lamp)[0].mean()  # night is dark
    ground = slice(130, 240)
    assert lit[ground].mean() > 2.0 * unlit[ground].mean()  # a pool of light where the dark was
    assert np.percentile(lit[ground], 95) > 2.0 * np.percentile(lit[ground], 5)  # and dark beside it


def test_night_raises_the_gain_and_with_it_the_noise(town):
    y = _sidewalk_y(town)

    def gain_and_noise(text: str) -> tuple[float, float]:
        with TownRenderer(town, parse_conditions(text), CameraConfig(), seed=5) as renderer:
            a = renderer.render(3.0, y, 0.0, time_s=0.0).astype(np.float32)
            b = renderer.render(3.0, y, 0.0, time_s=0.1).astype(np.float32)
            return renderer.sensor.gain, float(np.std(a - b) / np.sqrt(2) / (a + b).mean() * 2)

    gain_day, noise_day = gain_and_noise("noon,shot,autoexposure")  # noise relative to the level
    gain_night, noise_night = gain_and_noise("night")
    assert gain_day == pytest.approx(1.0) and noise_day > 0.005
    assert gain_night > 2.0 and noise_night > 1.3 * noise_day


def test_auto_exposure_adapts_with_a_lag_from_light_into_shade():
    cfg = SensorConfig(exposure_tau_s=0.4)
    sensor = Sensor(SensorModel(auto_exposure=True), cfg, fx=200.0, seed=0)
    pose = CameraPose(np.zeros(3), np.eye(3))
    bright, shade = np.full((24, 32, 3), 200, np.uint8), np.full((24, 32, 3), 20, np.uint8)
    for k in range(20):
        sensor.capture(bright, pose, 0.1 * k)
    first = sensor.capture(shade, pose, 2.0).mean()
    for k in range(1, 30):
        settled = sensor.capture(shade, pose, 2.0 + 0.1 * k).mean()
    assert first < 0.5 * settled  # dark at first, then the exposure catches up
    assert settled == pytest.approx(cfg.target_level, rel=0.1)


def test_fog_takes_the_contrast_of_distant_things(town):
    clear, foggy = _one(town, "noon"), _one(town, "noon,fog=25")
    far = (slice(40, 120), slice(100, 220))  # the street's far end, at the horizon
    assert foggy[far].std() < 0.6 * clear[far].std()
    near = slice(200, 240)
    assert abs(foggy[near].mean() - clear[near].mean()) < 0.25 * clear[near].mean()  # the ground nearby stays


def test_wet_ground_is_darker_and_glossy(town):
    dry, wet = _one(town, "noon"), _one(town, "noon,wet")
    ground = slice(150, 240)
    assert wet[ground].mean() < 0.8 * dry[ground].mean()


def test_snow_and_leaves_change_ground_and_crowns(town):
    summer, snow, leaves = _one(town, "noon"), _one(town, "noon,snow"), _one(town, "noon,leaves")
    ground = slice(150, 240)
    assert snow[ground].mean() > summer[ground].mean() + 15
    warmth = lambda img: float((img[ground, :, 0] - img[ground, :, 2]).mean())  # noqa: E731  red minus blue
    assert warmth(leaves) > warmth(summer) + 3
    models = {
        season: build_model(town, LIGHTING["noon"], hfov_deg=70, width=32, height=24, weather=Weather(season))
        for season in ("summer", "snow")
    }
    buildings = sum(p.kind in ("building", "core") for p in town.props)
    assert models["snow"].ngeom - models["summer"].ngeom == buildings  # a roof on every building
    crowns = [
        models[season].tex_data[models[season].tex_adr[models[season].texture("foliage").id] :][:3000]
        for season in ("summer", "snow")
    ]
    assert np.mean(crowns[1]) > np.mean(crowns[0]) + 40  # green crowns turned snowy


def test_shadows_change_the_frame_in_the_low_evening_sun(town):
    plain, shaded = _one(town, "evening"), _one(town, "evening,shadows")
    diff = np.abs(shaded - plain).mean(axis=2)
    assert (diff > 10).mean() > 0.05  # the shadows of the buildings and the street furniture


def test_gait_shakes_the_view_between_frames(town):
    y = _sidewalk_y(town)
    walk = [(3.0 + 0.1 * k, y, 0.0) for k in range(10)]  # 1 m/s at 10 Hz

    def vertical_shifts(text: str, camera: CameraConfig | None = None) -> np.ndarray:
        frames = _frames(town, parse_conditions(text), walk, camera)
        grey = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY).astype(np.float32)[:120] for f in frames]
        return np.array([cv2.phaseCorrelate(a, b)[0][1] for a, b in zip(grey, grey[1:], strict=False)])

    assert np.std(vertical_shifts("noon")) < 0.5
    gait = np.std(vertical_shifts("noon,gait"))
    assert gait > 2.0
    # the gait's magnitudes are the camera's settings (sim eval --sim-set camera.gait.pitch_deg=...)
    calm = simulator_settings(["camera.gait.pitch_deg=0.3", "camera.gait.jolt_probability=0"])["camera"]
    assert np.std(vertical_shifts("noon,gait", calm)) < 0.5 * gait
    for bad in (["gait.pitch_deg=1"], ["camera.gait.pitch=1"], ["camera.gait.pitch_deg=99"]):
        with pytest.raises(GuideNavError, match="gait"):
            simulator_settings(bad)


def test_gait_is_locked_to_the_stride_and_stops_with_the_robot():
    cfg = GaitConfig(amplitude_jitter=0.0, jolt_probability=0.0)
    gait = Gait(cfg, seed=1)
    dt, speed = 0.01, 1.0
    pitch = np.array([gait.offset(speed * dt * k, 0.0, dt * k).pitch_rad for k in range(1, 401)])  # 4 m
    crossings = np.count_nonzero(np.diff(np.sign(pitch)) != 0)
    assert abs(crossings / 2 - 4.0 / cfg.step_m) <= 1  # one pitch cycle per step: 2.5 Hz at 1 m/s
    assert np.max(np.abs(np.degrees(pitch))) == pytest.approx(cfg.pitch_deg, rel=0.05)
    still = [gait.offset(4.0, 0.0, 4.0 + dt * k) for k in range(1, 50)]
    assert max(abs(o.pitch_rad) + abs(o.roll_rad) + abs(o.dz_m) for o in still) < 1e-9


def test_real_sensor_noise_grows_with_the_signal(town):
    with TownRenderer(town, parse_conditions("noon,shot"), CameraConfig(), seed=5) as renderer:
        y = _sidewalk_y(town)
        frames = [renderer.render(3.0, y, 0.0, time_s=0.1 * k).astype(np.float32) for k in range(2)]
    mean, diff = (frames[0] + frames[1]) / 2, frames[0] - frames[1]
    dark, bright = mean < 60, mean > 160
    assert dark.sum() > 100 and bright.sum() > 100
    assert diff[bright].std() > 1.3 * diff[dark].std()


def test_motion_blur_follows_the_camera_motion(town):
    y = _sidewalk_y(town)
    turn = [(3.0, y, 0.0), (3.0, y, 0.3)]  # 3 rad/s: a sharp turn, or a jolt

    def sharpness(text: str) -> float:
        frame = _frames(town, parse_conditions(text), turn)[1]
        return float(cv2.Laplacian(cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY), cv2.CV_32F).var())

    assert sharpness("noon,motionblur") < 0.6 * sharpness("noon")


def test_jpeg_leaves_block_artefacts(town):
    raw, coded = _one(town, "noon"), _one(town, "noon,jpeg=40")
    assert 0.5 < np.abs(raw - coded).mean() < 10
