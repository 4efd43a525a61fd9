"""Safety layer: hard limits for any input, watchdog, LOST, arrival, invalid poses, e-stop."""

from __future__ import annotations

import math
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidenav.control.safe_driver import SafeDriver
from guidenav.control.safety import SafetyConfig, SafetyInputs, SafetyLayer
from guidenav.control.speed_profile import SpeedProfileConfig, profiled_stop_s
from guidenav.errors import GuideNavError
from guidenav.robots.null import NullRobot
from guidenav.types import Command, LocalizerState

CFG = SafetyConfig()
PROFILE = SpeedProfileConfig()
EPS = 1e-9
any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
states = st.sampled_from([None, *LocalizerState])
inputs_st = st.builds(
    SafetyInputs,
    fresh_frame=st.booleans(),
    localizer_state=states,
    goal_reached=st.booleans(),
    pose_valid=st.booleans(),
    paused=st.booleans(),
)
proposals = st.one_of(st.none(), st.builds(Command, any_float, any_float))
clock_steps = st.one_of(st.floats(0.0, 0.5), any_float)


def cruising(layer: SafetyLayer, t0: float = 0.0, ticks: int = 40) -> float:
    """Drive the layer up to full speed with fresh frames; returns the time of the last tick."""
    t = t0
    for i in range(ticks):
        t = t0 + 0.1 * i
        layer.apply(
            Command(10.0, 0.0, "go"),
            SafetyInputs(fresh_frame=True, localizer_state=LocalizerState.TRACKING),
            t,
        )
    return t


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(proposals, inputs_st, clock_steps), min_size=1, max_size=40))
def test_outputs_never_exceed_velocity_or_acceleration_limits(ticks):
    layer = SafetyLayer(CFG)
    prev, now, last_now = layer.last_command, 0.0, None
    for proposal, inputs, step in ticks:
        now = now + step if math.isfinite(step) else step
        cmd = layer.apply(proposal, inputs, now).command
        dt = CFG.nominal_dt_s
        if last_now is not None and math.isfinite(now) and math.isfinite(now - last_now) and now >= last_now:
            dt = min(now - last_now, CFG.max_dt_s)
        elif last_now is not None and math.isfinite(now):
            dt = CFG.nominal_dt_s
        assert math.isfinite(cmd.v) and math.isfinite(cmd.w)
        assert -CFG.v_reverse_max - EPS <= cmd.v <= CFG.v_max + EPS and abs(cmd.w) <= CFG.w_max + EPS
        assert abs(cmd.v - prev.v) <= max(CFG.accel_v, CFG.stop_decel_v) * dt + EPS
        assert abs(cmd.w - prev.w) <= max(CFG.accel_w, CFG.stop_decel_w) * dt + EPS
        if abs(cmd.v) > abs(prev.v) + EPS:
            assert abs(cmd.v) - abs(prev.v) <= CFG.accel_v * dt + EPS
        prev = cmd
        if math.isfinite(now):
            last_now = now
        else:
            now = last_now if last_now is not None else 0.0


def test_stale_frames_stop_within_half_a_second_of_the_last_frame():
    layer = SafetyLayer(CFG)
    last_frame = cruising(layer)
    assert math.isclose(layer.last_command.v, CFG.v_max)
    t, events = last_frame, []
    speeds = {}
    while True:
        t += 0.1
        decision = layer.apply(Command(10.0, 0.0, "go"), SafetyInputs(fresh_frame=False), t)
        events += decision.events
        speeds[round(t - last_frame, 1)] = decision.command.v
        if t > last_frame + 4.0:
            break
    assert speeds[0.2] == CFG.v_max  # still fresh enough
    assert speeds[0.4] < CFG.v_max  # stale: slowing, by the speed profile
    # at rest within the profile's stop from top speed (and a tick) after it was noticed
    at_rest = CFG.stale_after_s + profiled_stop_s(CFG.v_max, PROFILE.decel_max, PROFILE.jerk) + 0.2
    assert all(v == 0.0 for k, v in speeds.items() if k >= at_rest)
    assert events == ["stale"]


def test_lost_stops_and_reports_once():
    layer = SafetyLayer(CFG)
    t = cruising(layer)
    events = []
    for i in range(1, 31):
        decision = layer.apply(Command(0.8, 0.0), SafetyInputs(True, LocalizerState.LOST), t + 0.1 * i)
        events += decision.events
    assert decision.command.v == 0.0 and decision.stopping and events == ["lost"]


def test_goal_reached_stops_and_stays_stopped():
    layer = SafetyLayer(CFG)
    t = cruising(layer)
    layer.apply(Command(0.8, 0.0), SafetyInputs(True, LocalizerState.TRACKING, goal_reached=True), t + 0.1)
    for i in range(2, 40):
        decision = layer.apply(Command(0.8, 0.0), SafetyInputs(True, LocalizerState.TRACKING), t + 0.1 * i)
    assert decision.command.v == 0.0 and decision.command.reason == "arrived"


def test_invalid_poses_slow_down_then_stop():
    layer = SafetyLayer(CFG)
    t = cruising(layer)
    speeds = []
    for i in range(1, CFG.invalid_poses_to_stop + 30):
        d = layer.apply(
            Command(0.8, 0.0), SafetyInputs(True, LocalizerState.TRACKING, pose_valid=False), t + 0.1 * i
        )
        speeds.append(d.command.v)
    assert all(b <= a for a, b in zip(speeds, speeds[1:], strict=False))
    assert 0.0 < speeds[0] < CFG.v_max and speeds[-1] == 0.0
    # one valid estimate clears the run and the robot accelerates again, gently
    d = layer.apply(Command(0.8, 0.0), SafetyInputs(True, LocalizerState.TRACKING, pose_valid=True), t + 10.0)
    assert 0.0 < d.command.v <= PROFILE.jerk * CFG.max_dt_s**2 + EPS  # the acceleration builds up


def test_estop_is_latched_until_reset():
    layer = SafetyLayer(CFG)
    t = cruising(layer)
    layer.estop()
    d = layer.apply(Command(0.8, 0.0), SafetyInputs(True, LocalizerState.TRACKING), t + 0.1)
    assert d.command == Command.stop("estop") and d.events == ("estop",)
    for i in range(2, 10):
        assert (
            layer.apply(Command(0.8, 0.0), SafetyInputs(True, LocalizerState.TRACKING), t + 0.1 * i).command.v
            == 0
        )
    layer.reset_estop()
    assert layer.apply(Command(0.8, 0.0), SafetyInputs(True, LocalizerState.TRACKING), t + 1.1).command.v > 0


def test_nonfinite_proposal_is_a_stop_and_never_passed_on():
    layer = SafetyLayer(CFG)
    t = cruising(layer)
    for i in range(1, 31):
        d = layer.apply(Command(math.nan, math.inf), SafetyInputs(True, LocalizerState.TRACKING), t + 0.1 * i)
        assert math.isfinite(d.command.v) and math.isfinite(d.command.w)
    assert d.command.v == 0.0 and d.command.reason == "nonfinite"


def test_clipping_keeps_the_arc():
    # the steepest ramps allowed: the speed limit is reached, on the proposal's arc all the way
    layer = SafetyLayer(SafetyConfig(accel_v=3.0, accel_w=4.0), SpeedProfileConfig(jerk=10.0))
    for i in range(20):
        d = layer.apply(Command(1.6, 0.4), SafetyInputs(True, LocalizerState.TRACKING), 0.1 * i)
        assert d.command.v > 0 and math.isclose(d.command.w / d.command.v, 0.25)
    assert math.isclose(d.command.v, 0.8) and math.isclose(d.command.w, 0.2)


def test_driver_is_the_only_sender_and_stops_on_close():
    robot = NullRobot()
    driver = SafeDriver(robot)
    driver.drive(Command(0.5, 0.0), SafetyInputs(True, LocalizerState.TRACKING), 0.0)
    driver.close()
    driver.close()
    kinds = [k for k, _ in robot.recent]
    assert kinds[0] == "send" and kinds[-1] == "stop" and len(kinds) > 2  # a ramp, then the final stop
    assert robot.recent[0][1].v <= CFG.accel_v * CFG.nominal_dt_s + EPS
    ramp = [cmd.v for _, cmd in list(robot.recent)[1:-1]]
    assert ramp[-1] == 0.0 and max(ramp) <= 0.5


def test_driver_estop_stops_at_once():
    robot = NullRobot()
    driver = SafeDriver(robot)
    driver.estop()
    assert robot.recent[-1][0] == "stop" and driver.safety.estopped
    driver.close()


def test_watchdog_stops_the_robot_when_drive_is_no_longer_called():
    robot = NullRobot()
    driver = SafeDriver(robot)
    driver.start_watchdog(time.monotonic, period_s=0.02)
    end = time.monotonic() + 0.4
    while time.monotonic() < end:  # the loop runs ...
        driver.drive(Command(0.8, 0.0), SafetyInputs(True, LocalizerState.TRACKING), time.monotonic())
        time.sleep(0.02)
    moving = robot.recent[-1][1].v
    time.sleep(2.0)  # ... then hangs inside one frame: nobody calls drive
    sent_while_hung = [cmd for kind, cmd in list(robot.recent) if cmd.reason == "stale"]
    assert moving > 0.0 and sent_while_hung and sent_while_hung[-1].v == 0.0
    decision = driver.drive(None, SafetyInputs(False), time.monotonic())
    assert "stale" in decision.events  # reported with the next tick the loop gets to run
    driver.close()


def test_bad_limits_are_refused():
    with pytest.raises(GuideNavError, match="safety.v_max must be > 0"):
        SafetyConfig(v_max=-1.0)
    with pytest.raises(GuideNavError, match="stop_decel"):
        SafetyConfig(stop_decel_v=0.5)
