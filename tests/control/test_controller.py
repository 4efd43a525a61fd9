"""Controller: limits hold for any pose, the heuristics fire where they should."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from guidenav.control.controller import ControlContext, Controller, ControllerConfig, polar_coordinates
from guidenav.types import Command, Pose2D, PoseEstimate, ScaleSource

CFG = ControllerConfig()
EPS = 1e-9
any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
scales = st.sampled_from(list(ScaleSource))


def estimate(x, y, yaw, scale=ScaleSource.GROUND_PLANE, valid=True) -> PoseEstimate:
    return PoseEstimate(valid=valid, pose=Pose2D(x, y, yaw) if valid else None, scale_source=scale)


def assert_within_limits(prev, cmd, dt):
    assert math.isfinite(cmd.v) and math.isfinite(cmd.w)
    assert abs(cmd.v) <= CFG.v_max + EPS and abs(cmd.w) <= CFG.w_max + EPS
    assert abs(cmd.v - prev.v) <= max(CFG.accel_v, CFG.decel_v) * dt + EPS
    assert abs(cmd.w - prev.w) <= max(CFG.accel_w, CFG.decel_w) * dt + EPS


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.tuples(any_float, any_float, any_float, any_float, st.booleans(), scales), min_size=1, max_size=30
    )
)
def test_outputs_never_exceed_velocity_or_acceleration_limits(steps):
    ctrl = Controller(CFG)
    prev = ctrl.command(estimate(0, 0, 0, valid=False))
    for x, y, yaw, yaw_ahead, valid, scale in steps:
        cmd = ctrl.command(
            estimate(x, y, yaw, scale, valid), ControlContext(dt_s=0.1, yaw_ahead_rad=yaw_ahead)
        )
        assert_within_limits(prev, cmd, 0.1)
        prev = cmd


@settings(max_examples=100, deadline=None)
@given(any_float, any_float)
def test_bad_time_steps_never_allow_big_jumps(dt, x):
    ctrl = Controller(CFG)
    cmd = ctrl.command(estimate(x, 0.0, 0.0), ControlContext(dt_s=dt))
    assert_within_limits(Command(0.0, 0.0), cmd, 3 * CFG.nominal_dt_s)


def test_nan_pose_is_a_stop_target():
    ctrl = Controller(CFG)
    for _ in range(50):
        ctrl.command(estimate(5.0, 0.0, 0.0))
    assert ctrl.command(estimate(5.0, 0.0, 0.0)).v > 0.7
    for _ in range(20):
        cmd = ctrl.command(estimate(math.nan, 0.0, 0.0))
    assert cmd.v == 0.0 and cmd.w == 0.0 and "non-finite" in cmd.reason


def test_polar_coordinates():
    rho, alpha, beta = polar_coordinates(1.0, 1.0, math.pi / 2)
    assert (
        math.isclose(rho, math.sqrt(2))
        and math.isclose(alpha, math.pi / 4)
        and math.isclose(beta, math.pi / 4)
    )


def settle(ctrl, est, ctx=None, ticks=60):
    for _ in range(ticks):
        cmd = ctrl.command(est, ctx or ControlContext(dt_s=0.1))
    return cmd


def test_law_far_target_ahead_drives_near_v_max_straight():
    cmd = settle(Controller(CFG), estimate(5.0, 0.0, 0.0))
    assert math.isclose(cmd.v, CFG.v_max * (1 - math.exp(-CFG.k_rho * 5.0)), rel_tol=1e-6)
    assert cmd.w == 0.0 and cmd.reason == "approach"


def test_target_on_the_left_turns_left():
    assert settle(Controller(CFG), estimate(2.0, 0.5, 0.0)).w > 0


def test_large_bearing_error_damps_speed():
    cmd = settle(Controller(CFG), estimate(0.15, 2.0, 0.0))  # keyframe ~86 deg to the left
    assert "heading_damped" in cmd.reason and cmd.v < 0.2 and cmd.w > 0


def test_keyframe_behind_with_the_robots_heading_is_passed_not_turned_to():
    cmd = settle(Controller(CFG), estimate(-0.5, 0.1, 0.1))
    assert "passed" in cmd.reason and cmd.v > 0.2 and cmd.w > 0  # walks on, turning onto its heading


def test_target_behind_and_facing_back_turns_on_the_spot():
    cmd = settle(Controller(CFG), estimate(-2.0, 0.1, 2.5))
    assert cmd.v == 0.0 and abs(cmd.w) > 0


def test_turn_ahead_slows_down_before_the_turn():
    straight = settle(Controller(CFG), estimate(3.0, 0.0, 0.0), ControlContext(dt_s=0.1, yaw_ahead_rad=0.0))
    turning = settle(
        Controller(CFG), estimate(3.0, 0.0, 0.0), ControlContext(dt_s=0.1, yaw_ahead_rad=-math.pi / 2)
    )
    assert "turn_ahead" in turning.reason
    assert math.isclose(turning.v, straight.v * CFG.turn_min_speed_scale, rel_tol=1e-6)


def test_coordinated_scaling_keeps_curvature():
    ctrl = Controller(
        ControllerConfig(k_alpha=5.0, heading_damping_start_rad=3.0, heading_damping_stop_rad=3.1)
    )
    target = ctrl.target(estimate(3.0, 1.0, 0.3), ControlContext())
    raw_v = CFG.v_max * (1 - math.exp(-CFG.k_rho * math.hypot(3.0, 1.0)))
    _, alpha, beta = polar_coordinates(3.0, 1.0, 0.3)
    raw_w = 5.0 * alpha + CFG.k_beta * beta
    assert math.isclose(abs(target.w), CFG.w_max) and math.isclose(target.w / target.v, raw_w / raw_v)


def test_near_goal_branches_fire_with_metric_translation_and_never_with_unit():
    """The same direction to a keyframe 0.4 m / 0.15 m away, metric vs the paper's unit length."""
    for distance, branch in ((0.4, "near_goal"), (0.15, "final_align")):
        direction = (distance * math.cos(0.1), distance * math.sin(0.1))
        metric = settle(Controller(CFG), estimate(*direction, 0.2, ScaleSource.GROUND_PLANE))
        assert branch in metric.reason
        unit = (math.cos(0.1), math.sin(0.1))  # what the paper's estimator hands over: length 1
        paper = settle(Controller(CFG), estimate(*unit, 0.2, ScaleSource.UNIT))
        assert "near_goal" not in paper.reason and "final_align" not in paper.reason
        assert paper.v > metric.v  # unit length: full approach speed right up to the keyframe


def test_final_alignment_turns_towards_keyframe_heading():
    cmd = settle(Controller(CFG), estimate(0.05, 0.0, 0.4))
    assert "final_align" in cmd.reason and cmd.w > 0


def test_acceleration_from_rest_is_gradual():
    ctrl = Controller(CFG)
    first = ctrl.command(estimate(5.0, 0.0, 0.0), ControlContext(dt_s=0.1))
    assert math.isclose(first.v, CFG.accel_v * 0.1)


def test_invalid_pose_holds_last_command():
    ctrl = Controller(CFG)
    moving = settle(ctrl, estimate(5.0, 0.0, 0.0))
    held = ctrl.command(estimate(0, 0, 0, valid=False))
    assert held.v == moving.v and held.reason == "hold: no pose"
