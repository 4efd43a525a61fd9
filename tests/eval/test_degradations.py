"""The real-image evaluations' degradations (``eval.degradations``): each level changes the image
as its simulator knob does, is seeded, and reaches the query images only; one table row per level."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from guidenav.errors import GuideNavError
from guidenav.eval import heading as heading_eval
from guidenav.eval.degradations import (
    DEFAULT_LEVELS,
    LOW_LIGHT_EXPOSURE,
    degrade,
    fx_like_simulator,
    parse_degradations,
)
from guidenav.eval.kitti_route_frame.command import repeat_settings, teach_structure
from guidenav.eval.kitti_route_frame.protocol import KITTI_CAMERA_HEIGHT_M, structure_config
from guidenav.eval.kitti_route_frame.report import degraded_rows
from guidenav.eval.pose_datasets import GriefPlace
from guidenav.perception.features import LocalFeatures
from guidenav.perception.heading import ShiftEstimate
from guidenav.sim.sensor import SensorConfig

FX = 300.0


def _texture(height: int = 96, width: int = 128) -> np.ndarray:
    """Grey blocks of 8x8 pixels: edges both ways, levels clear of 0 and 255."""
    blocks = np.random.default_rng(5).uniform(40, 200, (height // 8, width // 8))
    return np.kron(blocks, np.ones((8, 8)))[..., None].repeat(3, axis=2).astype(np.uint8)


def test_every_default_level_changes_the_image_and_is_seeded():
    image = _texture()
    levels = parse_degradations(DEFAULT_LEVELS)
    assert levels[0].name == "none" and levels[0].is_none
    assert np.array_equal(degrade(image, levels[0], FX, "a"), image)
    for level in levels[1:]:
        out = degrade(image, level, FX, "a")
        assert out.shape == image.shape and out.dtype == np.uint8
        assert np.abs(out.astype(float) - image).mean() > 0.5, level.name
        assert np.array_equal(out, degrade(image, level, FX, "a")), level.name  # seeded


def test_noise_and_exposure_at_the_simulators_magnitudes():
    flat = np.full((80, 80, 3), 100, np.uint8)
    noise = parse_degradations("noise=4")[1]
    a, b = degrade(flat, noise, FX, "a"), degrade(flat, noise, FX, "b")
    assert (a.astype(float) - 100).std() == pytest.approx(4.0, abs=0.3)
    assert not np.array_equal(a, b)  # each image its own noise
    dark = degrade(flat, parse_degradations("exposure=0.6")[1], FX, "a")
    assert np.all(dark == 60)


def test_motion_blur_is_vertical_and_scales_with_the_focal_length():
    rows = np.zeros((64, 64, 3), np.uint8)
    rows[::4] = 255  # horizontal lines: a vertical blur smears them
    columns = np.ascontiguousarray(rows.transpose(1, 0, 2))  # vertical lines: unchanged by it
    level = parse_degradations("motionblur=2.8")[1]
    assert np.abs(degrade(rows, level, FX, "a").astype(float) - rows).mean() > 10
    assert np.array_equal(degrade(columns, level, FX, "a"), columns)
    # on a longer focal length the same angle is more pixels
    short, long = (degrade(rows, level, fx, "a").astype(float) for fx in (200.0, 600.0))
    assert np.abs(long - rows).mean() > np.abs(short - rows).mean()
    assert fx_like_simulator(640) == pytest.approx(2 * fx_like_simulator(320))


def test_low_light_takes_the_simulators_exposure_and_its_noise_grows_with_the_gain():
    flat = np.full((80, 80, 3), 100, np.uint8)
    target = SensorConfig().target_level
    spread = {}
    for name, exposure in LOW_LIGHT_EXPOSURE.items():
        out = degrade(flat, parse_degradations(name)[1], FX, "a").astype(float)
        # auto-exposure brings the dark scene back to its target (less its half-level offset)
        assert out.mean() == pytest.approx(target - 0.5 * exposure, abs=2.0)
        spread[name] = out.std()
    assert spread["night"] > spread["dusk"] > 1.0


def test_levels_parse_and_refuse_bad_ones():
    levels = parse_degradations("harsh,dusk+motionblur=2.8")
    assert [lv.name for lv in levels] == ["none", "harsh", "dusk+motionblur=2.8"]
    harsh = levels[1]
    assert (harsh.exposure, harsh.noise_std, harsh.blur_px) == (0.6, 4.0, 0.9)
    assert levels[2].low_light == "dusk" and levels[2].blur_px == 2.8
    for bad, message in (
        ("fog", "unknown knob"),
        ("noise=x", "takes a number"),
        ("noise=0", "must be in"),
        ("exposure=9", "must be in"),
        ("dusk+night", "one of dusk and night"),
        ("noise=4,noise=4", "twice"),
        ("noise=4,,dusk", "empty level"),
    ):
        with pytest.raises(GuideNavError, match=message):
            parse_degradations(bad)


def _recording_heading():
    """A stand-in for the robot's heading: records what it extracts and which pairs it matches."""
    extracted, matched = [], []

    def extract(image):
        extracted.append(image.copy())
        return LocalFeatures(
            np.zeros((0, 2), np.float32), np.zeros((0, 8), np.float32), np.zeros(0), (64, 48)
        )

    def match(taught, live):
        matched.append((taught, live))
        return SimpleNamespace(points=lambda a, b: (np.zeros((0, 2)), np.zeros((0, 2))))

    heading = SimpleNamespace(
        extractor=SimpleNamespace(extract=extract),
        matcher=SimpleNamespace(match=match),
        shift_from_points=lambda a, b, width: ShiftEstimate(True, 0.0, 0, 0),
    )
    return heading, extracted, matched


def test_heading_degrades_the_query_images_only():
    rng = np.random.default_rng(1)
    images = [rng.integers(0, 255, (48, 64, 3), dtype=np.uint8) for _ in range(4)]
    place = GriefPlace(1, (), np.zeros((4, 4)))
    taught = [
        LocalFeatures(np.zeros((0, 2), np.float32), np.zeros((0, 8), np.float32), np.zeros(0), (64, 48))
        for _ in images
    ]
    levels = tuple(parse_degradations("noise=4,night"))
    heading, extracted, matched = _recording_heading()
    errors = {level.name: [] for level in levels}
    heading_eval._degraded_errors(heading, place, images, taught, [2], levels, errors)
    # only session 2, the query, is degraded and extracted again, once per degraded level
    fx = fx_like_simulator(64)
    expected = [degrade(images[2], level, fx, "grief_stromovka/1/2") for level in levels[1:]]
    assert len(extracted) == len(expected)
    assert all(np.array_equal(a, b) for a, b in zip(extracted, expected, strict=True))
    # every match puts a taught session's own features first, against session 2's live ones
    assert all(any(t is f for f in taught[:2] + taught[3:]) for t, _ in matched)
    assert sum(live is taught[2] for _, live in matched) == 3  # the none level
    assert {name: len(e) for name, e in errors.items()} == {"none": 3, "noise=4": 3, "night": 3}


def test_route_frame_degraded_table_has_a_row_per_level():
    def record(along: float) -> dict:
        return {
            "status": "tracking",
            "kind": "pnp",
            "accepted": True,
            "start": False,
            "along_error_m": along,
            "lateral_error_m": 0.0,
            "heading_error_deg": 0.0,
        }

    sequence = {
        "modes": {"pnp": {"records": [record(0.1)]}},
        "degraded": {"noise=4": {"records": [record(0.2)]}, "night": {"records": [record(0.4)]}},
    }
    rows = degraded_rows([sequence, sequence], ["none", "noise=4", "night"])
    assert [(r["level"], r["default"], r["frames"]) for r in rows] == [
        ("none", True, 2),
        ("noise=4", False, 2),
        ("night", False, 2),
    ]
    assert [r["along_m_p50"] for r in rows] == pytest.approx([0.1, 0.2, 0.4])


def test_route_frame_settings_read_what_the_protocol_reads():
    settings, overrides = repeat_settings(["measurement.pnp.tilt_sigma_deg=0"])
    assert settings.measurement.pnp.tilt_sigma_deg == 0 and overrides == {
        "measurement": {"pnp": {"tilt_sigma_deg": 0}}
    }
    with pytest.raises(GuideNavError, match="reads only"):
        repeat_settings(["controller.v_max=0.5"])
    with pytest.raises(GuideNavError, match="every mode"):
        repeat_settings(["measurement.mode=two_view"])
    with pytest.raises(GuideNavError):
        repeat_settings(["measurement.pnp.tilt_sigma_deg=-1"])


def test_route_frame_teach_settings_reach_the_structure_with_kittis_mount():
    config, overrides = teach_structure(["structure.tilt_sigma_deg=0"])
    assert config.tilt_sigma_deg == 0 and overrides == {"structure": {"tilt_sigma_deg": 0}}
    kitti = structure_config(config)
    assert kitti.tilt_sigma_deg == 0 and kitti.camera_height_m == KITTI_CAMERA_HEIGHT_M
    with pytest.raises(GuideNavError, match="reads only structure"):
        teach_structure(["quality.min_sharpness=1"])
    with pytest.raises(GuideNavError, match="KITTI's own"):
        teach_structure(["structure.camera_height_m=1.0"])
    with pytest.raises(GuideNavError):
        teach_structure(["structure.tilt_sigma_deg=99"])
