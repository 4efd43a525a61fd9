"""The robot-state gate in front of every command (control/robot_gate.py, SafeDriver.drive).

The robots' own states over real DDS are in tests/robots/test_go2_state_gate.py and
test_ros2_dds.py; here a scripted robot and clock check the rules themselves.
"""

from __future__ import annotations

import math

import pytest

from guidenav.control.robot_gate import HOLD_EVENT, NO_STATE, READY_EVENT, RobotGate, RobotGateConfig
from guidenav.control.safe_driver import SafeDriver
from guidenav.control.safety import SafetyConfig, SafetyInputs, SafetyLayer
from guidenav.control.speed_profile import SpeedProfileConfig
from guidenav.errors import GuideNavError
from guidenav.robots.base import RobotState
from guidenav.traveller.announcer import message_for
from guidenav.types import Command, LocalizerState

TRACKING = SafetyInputs(fresh_frame=True, localizer_state=LocalizerState.TRACKING)
CFG = SafetyConfig()
EPS = 1e-9


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class ScriptedRobot:
    """A robot whose state the test sets; it records what it is sent."""

    name = "scripted"
    command_timeout_s = None
    timeout_note = "test robot"

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.ready, self.reason, self.v, self.w = True, "", 0.0, 0.0
        self.silent = False  # the state stops arriving
        self.received_at = clock()
        self.sent: list[Command] = []
        self.recovered = 0

    def state(self) -> RobotState:
        if not self.silent:
            self.received_at = self.clock()
        return RobotState(self.received_at, self.ready, self.reason, self.v, self.w)

    def send(self, cmd: Command) -> None:
        self.sent.append(cmd)

    def stop(self) -> None:
        self.sent.append(Command.stop("stop"))

    def close(self) -> None:
        """Nothing to release."""

    def recover(self) -> bool:
        self.recovered += 1
        return True


def test_a_robot_without_state_is_never_held():
    gate = RobotGate()
    for _ in range(3):
        verdict = gate.check(None)
        assert verdict.ready and not verdict.events and verdict.resume_from is None


def test_a_hold_is_said_once_again_on_a_new_reason_and_as_a_bounded_reminder():
    clock = Clock()
    gate = RobotGate(RobotGateConfig(remind_every_s=5.0), clock=clock)
    said = []
    for _ in range(100):  # 10 s at 10 Hz, the state stale from the start
        said += gate.check(RobotState(received_at=99.0, ready=True)).events
        clock.t += 0.1
    assert said == [f"{HOLD_EVENT}:{NO_STATE}"] * 2  # at once, then once per 5 s
    said = []
    for reason in ("remote controller in use", "remote controller in use", "battery 5 %"):
        verdict = gate.check(RobotState(clock(), False, reason))
        said += verdict.events
        assert not verdict.ready and verdict.reason == reason and gate.held == reason
    assert said == [f"{HOLD_EVENT}:remote controller in use", f"{HOLD_EVENT}:battery 5 %"]
    ready = gate.check(RobotState(clock(), True, v_mps=0.3, w_radps=-0.1))
    assert ready.ready and ready.events == (READY_EVENT,) and gate.held is None
    assert (ready.resume_from.v, ready.resume_from.w) == (0.3, -0.1)
    again = gate.check(RobotState(clock(), True, v_mps=0.3))
    assert again.events == () and again.resume_from is None  # the ramp is the driver's again
    assert message_for(f"{HOLD_EVENT}:battery 5 %") == "Robot stopped: battery 5 %. Waiting."
    assert message_for(READY_EVENT) == "Robot ready. Going on."


def test_the_battery_floor_holds_and_an_unmeasured_velocity_ramps_from_zero():
    clock = Clock()
    gate = RobotGate(RobotGateConfig(battery_floor=0.15), clock=clock)
    low = gate.check(RobotState(clock(), True, battery_share=0.14))
    assert not low.ready and low.reason == "battery 14 %"
    verdict = gate.check(RobotState(clock(), True, v_mps=math.nan, w_radps=None, battery_share=0.5))
    assert verdict.ready and (verdict.resume_from.v, verdict.resume_from.w) == (0.0, 0.0)
    with pytest.raises(GuideNavError, match="safety.robot_state.fresh_s"):
        RobotGateConfig(fresh_s=0.0)


def cruise(driver: SafeDriver, clock: Clock, ticks: int) -> list[Command]:
    out = []
    for _ in range(ticks):
        clock.t += 0.1
        out.append(driver.drive(Command(0.8, 0.0), TRACKING, clock.t).command)
    return out


def test_the_driver_brakes_to_zero_within_the_limits_holds_and_resumes_from_the_measured_speed():
    clock = Clock()
    robot = ScriptedRobot(clock)
    driver = SafeDriver(robot, SafetyLayer(CFG))
    driver.gate = RobotGate(CFG.robot_state, clock=clock)
    walking = cruise(driver, clock, 40)
    assert walking[-1].v == pytest.approx(0.8)
    assert not driver.recover()  # nothing holds it: a go changes nothing
    robot.ready, robot.reason = False, "Go2 mode 8 (recovery stand)"
    held = cruise(driver, clock, 30)
    steps = [a.v - b.v for a, b in zip([walking[-1], *held], held, strict=False)]
    assert all(step <= SpeedProfileConfig().decel_max * 0.1 + EPS for step in steps)  # the profile, no step
    assert held[-1] == Command.stop("robot: Go2 mode 8 (recovery stand)")
    assert robot.sent[-len(held):] == held
    assert driver.recover() and robot.recovered == 1
    robot.ready, robot.v = True, 0.6  # handed back walking at 0.6 m/s
    resumed = driver.drive(Command(0.8, 0.0), TRACKING, clock.t + 0.1)
    assert 0.6 < resumed.command.v <= 0.6 + CFG.accel_v * 0.1  # on from the measured speed
    assert READY_EVENT in resumed.events and not resumed.stopping
    driver.close()


def test_a_silent_robot_is_held_and_the_estop_stays_instant():
    clock = Clock()
    robot = ScriptedRobot(clock)
    driver = SafeDriver(robot, SafetyLayer(CFG))
    driver.gate = RobotGate(CFG.robot_state, clock=clock)
    cruise(driver, clock, 10)
    robot.silent = True
    decisions = []
    for _ in range(35):  # braked by the speed profile
        clock.t += 0.1
        decisions.append(driver.drive(Command(0.8, 0.0), TRACKING, clock.t))
    events = [e for d in decisions for e in d.events]
    assert events == [f"{HOLD_EVENT}:{NO_STATE}"] and decisions[-1].command.v == 0.0
    driver.estop()
    decision = driver.drive(Command(0.8, 0.0), TRACKING, clock.t + 0.1)
    assert decision.command == Command.stop("estop")
    assert not driver.recover() and robot.recovered == 0  # never while e-stopped
    driver.close()
