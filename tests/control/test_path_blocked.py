"""The path-blocked stop on synthetic depth: what stands in the walking corridor stops the robot,
the floor and what stands beside the corridor do not, the stop holds until the corridor has been
clear for a while, and the vision-only cue flags a large change in the lower image centre."""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidenav.control.path_blocked import (
    PathBlockedConfig,
    PathCheck,
    PathMonitor,
    appearance_obstacle,
    corridor_obstacle,
)
from guidenav.control.safety import SafetyInputs, SafetyLayer
from guidenav.errors import GuideNavError
from guidenav.mounting import CameraMount
from guidenav.types import CameraIntrinsics, Command, LocalizerState

INTR = CameraIntrinsics.from_fov(320, 240)
MOUNT = CameraMount(height_m=0.4)


def _depth(box: tuple[float, float, float] | None = None) -> np.ndarray:
    """Depth of a level camera 0.4 m above a flat floor, with an optional upright box
    (forward distance, lateral centre, half width; 1.2 m tall) in front of it."""
    v, u = np.mgrid[0:240, 0:320].astype(np.float64)
    right, down = (u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy
    depth = np.where(down > 1e-6, MOUNT.height_m / np.maximum(down, 1e-6), 0.0)  # 0: the sky, no return
    if box is not None:
        ahead, left, half = box
        lateral, height = -right * ahead, MOUNT.height_m - down * ahead
        hit = (np.abs(lateral - left) <= half) & (height >= 0.0) & (height <= 1.2)
        depth = np.where(hit & ((depth == 0) | (depth > ahead)), ahead, depth)
    return depth.astype(np.float32)


def test_something_in_the_corridor_is_found_at_its_distance_and_the_floor_is_not():
    config = PathBlockedConfig()
    assert corridor_obstacle(_depth(), INTR, MOUNT, config) == math.inf
    assert corridor_obstacle(_depth((1.5, 0.0, 0.2)), INTR, MOUNT, config) == pytest.approx(1.5, abs=0.02)
    beside = corridor_obstacle(_depth((1.5, 1.0, 0.2)), INTR, MOUNT, config)  # a pole 1 m to the left
    assert beside == math.inf
    noisy = _depth((2.0, 0.1, 0.3))
    noisy[::7, ::5] = np.nan  # holes in the depth carry nothing
    assert corridor_obstacle(noisy, INTR, MOUNT, config) == pytest.approx(2.0, abs=0.02)
    speck = _depth()
    speck[100:104, 150:154] = 1.2  # a few pixels are noise, not an obstacle
    assert corridor_obstacle(speck, INTR, MOUNT, config) == math.inf
    half = _depth((1.5, 0.0, 0.2))[::2, ::2]  # a depth image of another size than the colour one
    assert corridor_obstacle(half, INTR, MOUNT, config) == pytest.approx(1.5, abs=0.03)


def _tilted_depth(pitch_deg: float, roll_deg: float, box=None) -> np.ndarray:
    """Depth of the camera 0.4 m above a flat floor when the body pitches (nose down) and rolls,
    with an optional upright box (forward distance, lateral centre, half width, height)."""
    v, u = np.mgrid[0:240, 0:320].astype(np.float64)
    optical = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones_like(u)], axis=-1)
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    pitch = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    roll = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ray = optical @ (pitch @ roll @ MOUNT.camera_to_robot()).T  # robot axes: x ahead, y left, z up
    down = -ray[..., 2]
    depth = np.where(down > 1e-6, MOUNT.height_m / np.maximum(down, 1e-6), 0.0)
    if box is not None:
        ahead, left, half, tall = box
        t = ahead / np.maximum(ray[..., 0], 1e-6)
        lateral, height = t * ray[..., 1], MOUNT.height_m + t * ray[..., 2]
        hit = (np.abs(lateral - left) <= half) & (height >= 0.0) & (height <= tall)
        depth = np.where(hit & ((depth == 0) | (depth > t)), t, depth)
    return depth.astype(np.float32)


def test_a_walking_cameras_pitch_and_roll_do_not_raise_the_floor_into_the_corridor():
    config, fixed = PathBlockedConfig(), PathBlockedConfig(floor_max_tilt_deg=0.0)
    for pitch, roll in ((3.0, 0.0), (4.0, 1.5), (2.5, -2.0)):  # nose down
        floor = _tilted_depth(pitch, roll)
        assert corridor_obstacle(floor, INTR, MOUNT, fixed) < 3.5  # through the static mount: a wall
        assert corridor_obstacle(floor, INTR, MOUNT, config) == math.inf  # the frame's own floor
        person = _tilted_depth(pitch, roll, (1.8, 0.0, 0.25, 1.7))
        assert corridor_obstacle(person, INTR, MOUNT, config) == pytest.approx(1.8, abs=0.05)
        low = _tilted_depth(pitch, roll, (1.5, 0.1, 0.3, 0.25))  # a low box is not taken for floor
        assert corridor_obstacle(low, INTR, MOUNT, config) == pytest.approx(1.5, abs=0.05)
    # nose up, the static mount sinks the floor, and with it a low box, under the clearance
    low = _tilted_depth(-3.0, 0.0, (2.5, 0.0, 0.3, 0.22))
    assert corridor_obstacle(low, INTR, MOUNT, fixed) == math.inf
    assert corridor_obstacle(low, INTR, MOUNT, config) == pytest.approx(2.5, abs=0.05)
    step = _tilted_depth(0.0, 0.0, (0.6, 0.0, 2.0, 0.2))  # a 0.2 m step filling the view ahead
    assert corridor_obstacle(step, INTR, MOUNT, config) == pytest.approx(0.6, abs=0.05)


def test_the_block_starts_within_the_stop_distance_and_holds_until_clear_for_a_while():
    config = PathBlockedConfig(clear_for_s=2.0)
    monitor = PathMonitor(config)
    assert config.stop_distance(0.8) > config.stop_distance(0.0) == config.stop_distance_m
    assert not monitor.update(3.0, 0.8, 0.0)  # far ahead at walking pace: not yet
    assert monitor.update(config.stop_distance(0.8) - 0.1, 0.8, 0.2)
    assert monitor.update(math.inf, 0.0, 0.4)  # clear for the first time
    assert monitor.update(math.inf, 0.0, 2.0)
    assert monitor.update(0.9, 0.0, 2.2)  # back again: the clock restarts
    assert monitor.update(math.inf, 0.0, 2.4) and monitor.update(math.inf, 0.0, 4.3)
    assert not monitor.update(math.inf, 0.0, 4.5)  # clear for 2 s: go on
    with pytest.raises(GuideNavError, match="hard_stop_m"):
        PathBlockedConfig(standoff_m=1.5)


def _tick(layer: SafetyLayer, v: float, obstacle: float | None, now: float):
    inputs = SafetyInputs(fresh_frame=True, localizer_state=LocalizerState.TRACKING, obstacle_m=obstacle)
    return layer.apply(Command(v, 0.0), inputs, now)


def test_the_safety_layer_stops_for_a_blocked_path_says_so_and_goes_on_when_clear():
    layer = SafetyLayer()
    now = 0.0
    for _ in range(40):  # up to speed on a clear path
        decision = _tick(layer, 0.8, math.inf, now)
        now += 0.1
    assert decision.command.v == pytest.approx(0.8)
    decision = _tick(layer, 0.8, 1.5, now)  # a person steps in front
    assert decision.events == ("path_blocked",) and decision.stopping
    assert decision.command.v <= 0.8  # never faster while blocked, whatever is proposed
    speeds = []
    for _ in range(10):  # the follower brakes onto the obstacle: followed, never exceeded
        now += 0.1
        speeds.append(_tick(layer, max(0.0, speeds[-1] - 0.05) if speeds else 0.75, 1.4, now).command.v)
    assert all(b <= a for a, b in zip(speeds, speeds[1:], strict=False))
    now += 0.1
    assert _tick(layer, 0.5, 0.3, now).command.v < speeds[-1]  # too close: stop at once
    for _ in range(30):
        now += 0.1
        decision = _tick(layer, 0.8, 0.3, now)
    assert decision.command.v == 0.0
    events = []
    for _ in range(30):  # clear: 2 s later it goes on
        now += 0.1
        decision = _tick(layer, 0.8, math.inf, now)
        events += decision.events
    assert events == ["path_clear"] and decision.command.v > 0.0


def test_frames_without_depth_say_nothing_unless_the_vision_cue_is_on():
    rng = np.random.default_rng(1)
    facades = rng.integers(0, 256, (15, 20, 3), dtype=np.uint8)
    keyframe = np.ascontiguousarray(np.repeat(np.repeat(facades, 16, 0), 16, 1))
    keyframe[120:] = np.clip(150 + rng.normal(0, 8, (120, 320, 3)), 0, 255).astype(np.uint8)  # the pavement
    check = PathCheck(PathBlockedConfig(), INTR, MOUNT)
    assert check.obstacle(keyframe, None, keyframe) is None
    assert check.obstacle(keyframe, _depth((1.5, 0.0, 0.2)), keyframe) == pytest.approx(1.5, abs=0.02)
    vision = PathCheck(PathBlockedConfig(mode="vision"), INTR, MOUNT)
    assert vision.obstacle(keyframe, None, keyframe) == math.inf
    darker = (keyframe * 0.6).astype(np.uint8)  # evening: the same place, darker
    assert not appearance_obstacle(darker, keyframe, vision.config)
    blocked = keyframe.copy()
    blocked[120:, 110:210] = 25  # a person in dark clothes stands where the floor was
    assert vision.obstacle(blocked, None, keyframe) == vision.config.stop_distance_m  # a comfortable stop
    assert vision.obstacle(blocked, _depth(), keyframe) == vision.config.stop_distance_m  # depth unused
    off = PathCheck(PathBlockedConfig(mode="off"), INTR, MOUNT)
    assert off.obstacle(blocked, _depth((1.0, 0.0, 0.2)), keyframe) is None


def test_a_pause_or_a_wait_never_masks_an_obstacle_at_arms_length():
    layer = SafetyLayer()
    now = 0.0
    for _ in range(40):
        _tick(layer, 0.8, math.inf, now)
        now += 0.1
    tracking = LocalizerState.TRACKING
    inputs = SafetyInputs(fresh_frame=True, localizer_state=tracking, obstacle_m=0.6, paused=True)
    decision = layer.apply(Command(0.8, 0.0), inputs, now)
    assert decision.command.reason == "obstacle" and decision.command.v <= 0.8 - 0.3  # emergency braking
    blind = SafetyLayer()  # a blocked path slows the robot even if nothing brakes for it
    now = 0.0
    for _ in range(40):
        _tick(blind, 0.8, math.inf, now)
        now += 0.1
    speeds = []
    for _ in range(20):
        now += 0.1
        speeds.append(_tick(blind, 0.8, 1.5, now).command.v)  # a proposal that never slows
    cap = math.sqrt(2 * blind.config.path.decel * (1.5 - blind.config.path.standoff_m))
    assert cap - 0.05 <= speeds[-1] <= cap  # braked to the curve by the speed profile (never above it)
    assert all(b <= a for a, b in zip(speeds, speeds[1:], strict=False))
    assert blind.apply(None, SafetyInputs(fresh_frame=False), now + 0.05).command.v <= speeds[-1]  # held
