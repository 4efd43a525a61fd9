"""The speed profile: stops land on the stop point, turn caps are met, and neither the
deceleration nor the jerk of the commanded speed ever exceeds its limit, whatever is asked."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidenav.control.speed_profile import (
    PLAN_JERK_SHARE,
    SpeedGovernor,
    SpeedLimit,
    SpeedProfileConfig,
    allowed_speed,
    stop_curve,
)
from guidenav.errors import GuideNavError


def _drive(governor: SpeedGovernor, limits_at, dt: float, ticks: int, wanted: float = 0.8):
    x, speeds = 0.0, [governor.v]
    for _ in range(ticks):
        v = governor.speed(wanted, limits_at(x), dt)
        x += v * dt
        speeds.append(v)
    return x, np.array(speeds)


def _peaks(speeds: np.ndarray, dt: float) -> tuple[float, float, float]:
    """Peak deceleration, acceleration and |jerk|; the jerk while moving (standing still ends a
    stop's braking within one tick of at most ``STOPPED_M_S``)."""
    accel = np.diff(speeds) / dt
    jerk = np.diff(accel) / dt
    moving = speeds[2:] > 0
    return float(-accel.min()), float(accel.max()), float(np.abs(jerk[moving]).max())


@pytest.mark.parametrize("dt", [0.1, 0.2])
@pytest.mark.parametrize("stop_at", [4.0, 9.0])
def test_a_stop_lands_on_its_point_within_the_deceleration_and_jerk_limits(dt, stop_at):
    config = SpeedProfileConfig()
    governor = SpeedGovernor(config)
    governor.reset(0.8)
    x, speeds = _drive(governor, lambda x: [SpeedLimit(stop_at - x, 0.0)], dt, 300)
    assert speeds[-1] == 0.0 and x == pytest.approx(stop_at, abs=0.03)
    decel, _, jerk = _peaks(speeds, dt)
    assert decel <= config.decel_max + 1e-9
    assert jerk <= config.jerk + 1e-9


def test_a_turn_cap_is_met_at_the_turn_and_the_speed_comes_back_after_it():
    governor = SpeedGovernor()
    governor.reset(0.8)
    corner, cap = 8.0, 0.36
    x, speeds = 0.0, []
    at_corner = None
    for _ in range(200):
        limits = [SpeedLimit(corner - x, cap)] if x < corner else []
        v = governor.speed(0.8, limits, 0.2)
        if at_corner is None and x + v * 0.2 >= corner:
            at_corner = v
        x += v * 0.2
        speeds.append(v)
    assert at_corner is not None and at_corner <= cap + 0.02
    assert speeds[-1] == pytest.approx(0.8)
    decel, accel, jerk = _peaks(np.array(speeds), 0.2)
    assert decel <= 0.5 + 1e-9 and accel <= 0.4 + 1e-9 and jerk <= 0.8 + 1e-9


def test_the_braking_curve_fades_out_at_the_end_of_a_stop():
    config = SpeedProfileConfig()
    speed, decel = stop_curve(5.0, config.plan_decel, config.jerk)
    assert speed == pytest.approx(np.sqrt(2 * 0.3 * 5.0), rel=0.01) and decel == config.plan_decel
    tiny_speed, tiny_decel = stop_curve(0.001, config.plan_decel, config.jerk)
    assert 0 < tiny_speed < 0.02 and 0 < tiny_decel < config.plan_decel
    assert stop_curve(-0.2, 0.3, 0.8) == (0.0, 0.0)
    assert allowed_speed([], 0.3, 0.8) == (float("inf"), 0.0)
    slowest = allowed_speed([SpeedLimit(10.0, 0.5), SpeedLimit(1.0, 0.0)], 0.3, 0.8)[0]
    assert slowest == pytest.approx(stop_curve(1.0, 0.3, PLAN_JERK_SHARE * 0.8)[0])


@settings(max_examples=60, deadline=None)
@given(
    wanted=st.lists(st.floats(0.0, 1.2), min_size=5, max_size=60),
    stops=st.lists(st.floats(-1.0, 12.0), min_size=5, max_size=60),
    dt=st.sampled_from([0.1, 0.2]),
)
def test_no_request_makes_the_speed_brake_or_jolt_beyond_the_limits(wanted, stops, dt):
    """Jumping stop points (a relocalization) and a jumping wanted speed alike: the limits hold."""
    config = SpeedProfileConfig()
    governor = SpeedGovernor(config)
    speeds = [0.0]
    for v_wanted, stop in zip(wanted, stops, strict=False):
        speeds.append(governor.speed(v_wanted, [SpeedLimit(stop, 0.0)], dt))
    speeds = np.array(speeds)
    accel = np.diff(speeds) / dt
    assert np.all(speeds >= 0.0)
    assert accel.min() >= -config.decel_max - 1e-9 and accel.max() <= config.accel + 1e-9
    # jerk: bounded except where the speed reaches zero (standing still ends the braking)
    moving = (speeds[1:-1] > 0) & (speeds[2:] > 0)
    jerk = np.abs(np.diff(accel) / dt)[moving]
    assert jerk.size == 0 or jerk.max() <= config.jerk + 1e-9


def test_bad_settings_and_inputs_are_refused_or_ignored():
    with pytest.raises(GuideNavError, match="plan_decel"):
        SpeedProfileConfig(plan_decel=0.8, decel_max=0.5)
    with pytest.raises(GuideNavError, match="speed.jerk"):
        SpeedProfileConfig(jerk=0.0)
    governor = SpeedGovernor()
    governor.reset(0.5)
    assert governor.speed(0.8, [], float("nan")) == 0.5  # no time step: nothing changes
    assert governor.speed(float("nan"), [], 0.1) < 0.5  # a speed that is no number: it brakes
    assert allowed_speed([SpeedLimit(float("nan"), 0.0), SpeedLimit(5.0, 0.5)], 0.3, 0.8) == (0.0, 0.0)
