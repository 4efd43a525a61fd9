"""The telemetry's cmd_reason: what limited each command, through the real safety layer."""

from __future__ import annotations

from guidenav.control.safe_driver import SafeDriver
from guidenav.control.safety import SafetyLayer, SensorChecks
from guidenav.repeat.command_cause import steering_cause, stop_name
from guidenav.repeat.stops_and_safety import SafetyInput, StopsAndSafety
from guidenav.robots.null import NullRobot
from guidenav.types import Command
from repeat_fakes import AHEAD, TRACKING

FOLLOW = Command(0.8, 0.0, "pursuit")


def _drive(step: StopsAndSafety, now: float, proposal: Command | None, paused: bool = False):
    fresh = proposal is not None
    return step.drive(SafetyInput(fresh, proposal, TRACKING, AHEAD, fresh, None, paused, SensorChecks(), now))


def _at_speed() -> tuple[StopsAndSafety, float]:
    step, now = StopsAndSafety(SafeDriver(NullRobot(), SafetyLayer())), 0.0
    while step.sent.v < FOLLOW.v:
        now += 0.1
        _drive(step, now, FOLLOW)
    return step, now


def test_the_steering_speed_is_follow_and_its_own_slowdowns_keep_their_names():
    step, now = _at_speed()
    assert _drive(step, now + 0.1, FOLLOW).cause == "follow"
    assert _drive(step, now + 0.2, Command(0.7, 0.0, "pursuit+stop_ahead")).cause == "stop_ahead"
    assert _drive(step, now + 0.3, Command(0.6, 0.1, "pursuit+turn")).cause == "turn"
    assert steering_cause("pursuit+turn_ahead") == "turn_ahead" and steering_cause("polar") == "follow"
    assert stop_name("robot: no cmd_vel subscriber") == "robot_hold:no cmd_vel subscriber"


def test_a_stale_stop_between_ticks_is_the_cause_until_the_speed_is_regained():
    step, now = _at_speed()
    safety = step.driver.safety
    # the loop stalls: the watchdog brakes for the stale camera (on the speed profile, as every
    # stop but the e-stop), as SafeDriver._watch_once does, for 1.5 s
    for k in range(1, 76):
        safety.watch(now + 0.3 + 0.02 * k, 0.02)
    assert 0.0 < safety.last_command.v < 0.5 and safety.last_command.reason == "stale"
    now += 1.5
    back = _drive(step, now + 0.4, FOLLOW)  # a fresh frame: no stop holds any more
    assert back.command.v < 0.6 and back.command.reason == "pursuit"  # the command's own reason...
    assert back.cause == "stale"  # ...is not what limited it
    held = _drive(step, now + 0.5, None)  # no fresh frame: the command and its cause are kept
    assert held.cause == "stale"
    causes, t = [], now + 0.5
    while step.sent.v < FOLLOW.v - 1e-3:
        t += 0.1
        causes.append(_drive(step, t, FOLLOW).cause)
    assert set(causes[:-1]) == {"stale"}
    assert _drive(step, t + 0.1, FOLLOW).cause == "follow"


def test_a_stop_that_holds_names_itself_and_so_does_the_way_back():
    step, now = _at_speed()
    # a pause brakes on the speed profile: its jerk limit first lets the acceleration fade
    paused = [_drive(step, now + 0.1 * k, FOLLOW, paused=True) for k in range(1, 11)]
    assert [d.cause for d in paused] == ["paused"] * 10 and paused[-1].command.v < FOLLOW.v
    resumed = _drive(step, now + 1.1, FOLLOW)
    assert resumed.command.v < FOLLOW.v and resumed.cause == "paused"
