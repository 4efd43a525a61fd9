"""The go2 robot's state gate over real DDS, against a fake Go2 in another process.

The fake (``FAKE_GO2_ROBOT``) is the SDK's own RPC server named "sport", answering Move,
StopMove and BalanceStand, and publishing the sport-mode state (100 Hz) and the low state
(50 Hz, battery and remote) on loopback; the test sets its state through stdin, one JSON
object a line, and reads back the calls it received. In every case the robot, walking under
``SafeDriver``, is held at zero (an emergency ramp, then zero Moves), says why once, and when
the state allows motion again its next command ramps from the velocity the fake reports.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time

import pytest

from go2_fake import FAKE_GO2_START, require_unitree_sdk

require_unitree_sdk()

from guidenav.control.robot_gate import HOLD_EVENT, NO_STATE, READY_EVENT  # noqa: E402
from guidenav.control.safe_driver import SafeDriver  # noqa: E402
from guidenav.control.safety import (  # noqa: E402
    SafetyConfig,
    SafetyDecision,
    SafetyInputs,
    SafetyLayer,
)
from guidenav.control.speed_profile import SpeedProfileConfig  # noqa: E402
from guidenav.robots import create_robot  # noqa: E402
from guidenav.types import Command, LocalizerState  # noqa: E402

FAKE_GO2_ROBOT = FAKE_GO2_START + """
import struct, threading
from unitree_sdk2py.go2.sport.sport_api import (SPORT_API_ID_BALANCESTAND, SPORT_API_ID_MOVE,
                                                SPORT_API_ID_STOPMOVE, SPORT_API_VERSION, SPORT_SERVICE_NAME)

robot = {"mode": 1, "error_code": 0, "body_height": 0.32, "speed": 0.0, "soc": 90, "remote": False}
robot.update(json.loads(sys.argv[3]))
calls, lock, done = [], threading.Lock(), threading.Event()

class FakeSportService(Server):
    def __init__(self):
        super().__init__(SPORT_SERVICE_NAME)

    def Init(self):
        self._SetApiVersion(SPORT_API_VERSION)
        self._RegistHandler(SPORT_API_ID_MOVE, self.move, False)
        self._RegistHandler(SPORT_API_ID_STOPMOVE, self.stop_move, False)
        self._RegistHandler(SPORT_API_ID_BALANCESTAND, self.balance_stand, False)

    def move(self, parameter):
        p = json.loads(parameter)
        with lock:
            calls.append(["Move", p["x"], p["z"]])
        return 0, ""

    def stop_move(self, parameter):
        with lock:
            calls.append(["StopMove"])
        return 0, ""

    def balance_stand(self, parameter):
        with lock:
            calls.append(["BalanceStand"])
            robot.update(mode=1, body_height=0.32)
        return 0, ""

def commands():
    for line in sys.stdin:
        order = json.loads(line)
        with lock:
            robot.update(order.get("set", {}))
            if order.get("calls"):
                print("CALLS " + json.dumps(calls), flush=True)
    done.set()

service = FakeSportService()
service.Init()
service.Start(False)
sport_publisher = ChannelPublisher("rt/sportmodestate", SportModeState_)
sport_publisher.Init()
low_publisher = ChannelPublisher("rt/lf/lowstate", LowState_)
low_publisher.Init()
sport, low = unitree_go_msg_dds__SportModeState_(), unitree_go_msg_dds__LowState_()
threading.Thread(target=commands, daemon=True).start()
deadline, tick = time.monotonic() + float(sys.argv[2]), 0
while not done.is_set() and time.monotonic() < deadline:
    with lock:
        sport.mode, sport.error_code = robot["mode"], robot["error_code"]
        sport.body_height = robot["body_height"]
        sport.velocity = [robot["speed"], 0.0, 0.0]
        low.bms_state.soc = robot["soc"]
        remote = bytearray(40)
        if robot["remote"]:
            struct.pack_into("<f", remote, 20, 0.8)  # ly: the left stick pushed forward
        low.wireless_remote = list(remote)
    sport_publisher.Write(sport)
    if tick % 2 == 0:
        low_publisher.Write(low)
    tick += 1
    time.sleep(0.01)
"""

NORMAL = {"mode": 1, "error_code": 0, "body_height": 0.32, "speed": 0.0, "soc": 90, "remote": False}
TRACKING = SafetyInputs(fresh_frame=True, localizer_state=LocalizerState.TRACKING)
CRUISE = Command(0.5, 0.0, "test")
LIMITS = SafetyConfig()
EPS = 1e-9


class FakeGo2:
    """The fake Go2 process: its state set, its calls read, through its stdin and stdout."""

    def __init__(self, domain: int, state: dict) -> None:
        self.peer = subprocess.Popen(
            [sys.executable, "-c", textwrap.dedent(FAKE_GO2_ROBOT), str(domain), "60", json.dumps(state)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=dict(os.environ),
        )

    def _order(self, order: dict) -> None:
        self.peer.stdin.write(json.dumps(order) + "\n")
        self.peer.stdin.flush()

    def set(self, **state) -> None:
        self._order({"set": state})

    def calls(self) -> list:
        self._order({"calls": True})
        while True:
            line = self.peer.stdout.readline()
            assert line, f"the fake Go2 died: {self.peer.stderr.read()[-1000:]}"
            if line.startswith("CALLS "):
                return json.loads(line[len("CALLS "):])

    def last_moves(self, sent: list[float]) -> list[float]:
        """The v of the last ``len(sent)`` Moves received, once they are ``sent`` (bounded wait:
        the last few may still be on their way)."""
        deadline = time.monotonic() + 5.0
        while True:
            moves = [call[1] for call in self.calls() if call[0] == "Move"][-len(sent):]
            if moves == sent or time.monotonic() > deadline:
                return moves
            time.sleep(0.05)

    def kill(self) -> None:
        if self.peer.poll() is None:
            self.peer.kill()
        self.peer.communicate()


@pytest.fixture(scope="module")
def fake(go2_domain):
    """One fake Go2 for the module (starting one takes seconds); each test sets its state."""
    holder = {"fake": FakeGo2(go2_domain, NORMAL)}
    yield holder
    holder["fake"].kill()


@pytest.fixture
def driver(fake, go2_domain):
    fake["fake"].set(**NORMAL)
    robot = create_robot(
        "go2",
        {
            "domain_id": go2_domain,
            "network_interface": "lo",
            "connect_timeout_s": 15.0,
            "remote_release_s": 0.5,
        },
    )
    driver = SafeDriver(robot, SafetyLayer(LIMITS))
    yield driver
    driver.close()


def drive(driver: SafeDriver, until, timeout_s: float = 3.0) -> list[tuple[float, SafetyDecision]]:
    """Drive at 20 Hz towards 0.5 m/s until ``until(decision)`` holds (or ``timeout_s``): the ticks."""
    ticks = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        now = time.monotonic()
        ticks.append((now, driver.drive(CRUISE, TRACKING, now)))
        if until(ticks[-1][1]):
            break
        time.sleep(0.05)
    return ticks


def held(decision: SafetyDecision) -> bool:
    return decision.command.reason.startswith("robot:")


def walk_then_hold(driver: SafeDriver, fake: FakeGo2, fault: dict, reason: str) -> list:
    """Walk up to 0.3 m/s, then ``fault``: the command ramps down to zero by the speed profile
    (no faster than its deceleration), ``reason`` is said once, and zero holds."""
    walking = drive(driver, lambda d: d.command.v >= 0.3)
    assert walking[-1][1].command.v >= 0.3 and not any(held(d) for _, d in walking)
    fake.set(**fault)
    braking = drive(driver, lambda d: held(d) and d.command.v == 0.0)
    holding = drive(driver, lambda d: False, timeout_s=0.4)
    ticks = walking + braking + holding
    for (t0, before), (t1, after) in zip(ticks, ticks[1:], strict=False):
        assert before.command.v - after.command.v <= SpeedProfileConfig().decel_max * (t1 - t0) + EPS
    assert all(d.command.v == 0.0 and d.command.w == 0.0 and d.stopping for _, d in holding)
    said = [e for _, d in braking + holding for e in d.events if e.startswith(HOLD_EVENT)]
    assert len(said) == 1 and reason in said[0], said
    return ticks


def resume(driver: SafeDriver, measured: float, before: list) -> list:
    """The first command the state allows (after the held ticks ``before``) ramps from
    ``measured``, not from the held zero."""
    ticks = drive(driver, lambda d: not held(d))
    (t_held, last_held), (t_ready, ready) = (before + ticks)[-2:]
    assert held(last_held) and not held(ready) and READY_EVENT in ready.events
    step = LIMITS.accel_v * min(t_ready - t_held, LIMITS.max_dt_s)
    # on from the measured speed, the acceleration building up by the speed profile's jerk
    assert measured < ready.command.v <= min(CRUISE.v, measured + step) + 1e-6
    return ticks


def received_as_sent(fake: FakeGo2, ticks: list) -> None:
    """Over DDS, the fake got exactly the commands the driver sent: the zeros of the hold too."""
    sent = [d.command.v for _, d in ticks]
    assert fake.last_moves(sent) == sent


@pytest.mark.timeout(60)
def test_a_fall_holds_until_the_travellers_go_then_ramps_from_standstill(fake, driver):
    fake = fake["fake"]
    ticks = walk_then_hold(driver, fake, {"mode": 8}, "mode 8 (recovery stand)")
    fake.set(mode=1)  # the Go2 stood up by itself: still held, until the traveller says go
    waiting = drive(driver, lambda d: "say go to walk on" in d.command.reason)
    waiting += drive(driver, lambda d: False, timeout_s=0.3)
    assert all(held(d) and d.command.v == 0.0 for _, d in waiting)
    assert driver.recover()
    ticks += waiting
    ticks += resume(driver, 0.0, ticks)
    received_as_sent(fake, ticks)
    assert "BalanceStand" not in [c[0] for c in fake.calls()]  # it stood already: nothing asked


@pytest.mark.timeout(60)
def test_a_joint_locked_go2_stands_with_balancestand_on_go(fake, driver):
    fake = fake["fake"]
    ticks = walk_then_hold(driver, fake, {"mode": 6}, "mode 6 (joint lock), say go to stand it up")
    assert driver.recover()  # the fake answers BalanceStand and reports mode 1
    assert "BalanceStand" in [c[0] for c in fake.calls()]
    resume(driver, 0.0, ticks)


@pytest.mark.timeout(60)
def test_an_error_code_holds_while_it_lasts_then_ramps_from_the_measured_speed(fake, driver):
    fake = fake["fake"]
    ticks = walk_then_hold(driver, fake, {"error_code": 0x64}, "Go2 error code 0x64")
    assert not driver.recover()  # a go cannot clear a fault
    fake.set(error_code=0, speed=0.25)
    ticks += resume(driver, 0.25, ticks)
    received_as_sent(fake, ticks)


@pytest.mark.timeout(60)
def test_a_low_battery_holds_then_ramps_from_the_measured_speed(fake, driver):
    fake = fake["fake"]
    ticks = walk_then_hold(driver, fake, {"soc": 8}, "battery 8 %")
    fake.set(soc=60, speed=0.2)  # a fresh battery
    ticks += resume(driver, 0.2, ticks)
    received_as_sent(fake, ticks)


@pytest.mark.timeout(60)
def test_the_remote_taking_over_holds_until_it_is_left_alone(fake, driver):
    fake = fake["fake"]
    ticks = walk_then_hold(driver, fake, {"remote": True, "speed": 0.4}, "remote controller in use")
    fake.set(remote=False)  # let go of the stick: the robot walks on at 0.4 m/s for a moment
    back = resume(driver, 0.4, ticks)
    assert "remote controller in use" in back[0][1].command.reason  # held on for remote_release_s
    received_as_sent(fake, ticks + back)


@pytest.mark.timeout(60)
def test_the_link_vanishing_holds_and_its_return_ramps_from_the_measured_speed(fake, go2_domain, driver):
    walking = drive(driver, lambda d: d.command.v >= 0.3)
    assert walking[-1][1].command.v >= 0.3
    fake["fake"].kill()  # the Go2 is gone: no state, no service
    braking = drive(driver, lambda d: held(d) and d.command.v == 0.0)
    holding = drive(driver, lambda d: False, timeout_s=0.5)
    assert held(braking[-1][1]) and all(d.command.v == 0.0 for _, d in holding)
    said = [e for _, d in braking + holding for e in d.events if e.startswith(HOLD_EVENT)]
    assert said == [f"{HOLD_EVENT}:{NO_STATE}"]
    fake["fake"] = FakeGo2(go2_domain, {**NORMAL, "speed": 0.3})  # it comes back, still walking
    back = drive(driver, lambda d: not held(d), timeout_s=30.0)
    assert held(back[0][1]) and not held(back[-1][1])
    (t_held, _), (t_ready, ready) = back[-2], back[-1]
    step = LIMITS.accel_v * min(t_ready - t_held, LIMITS.max_dt_s)
    assert 0.3 < ready.command.v <= 0.3 + step + 1e-6 and READY_EVENT in ready.events  # on from 0.3
