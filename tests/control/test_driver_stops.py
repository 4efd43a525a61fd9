"""The stop path that does not depend on the main loop, and the sensor checks that fail closed.

The watchdog survives a robot that raises and polls the e-stop itself; it and ``close()`` ramp
by the speed profile over the real time between commands, never in one step; stale
odometry, a missing depth frame and a lost heartbeat stop the robot; long ticks slow it smoothly.
"""

from __future__ import annotations

import threading
import time

from guidenav.control.safe_driver import SafeDriver
from guidenav.control.safety import SafetyConfig, SafetyInputs, SafetyLayer, SensorChecks
from guidenav.control.speed_profile import SpeedProfileConfig
from guidenav.eval.exit_runs import RecordingRobot, pair_steps
from guidenav.types import Command, LocalizerState

CFG = SafetyConfig()
FAST = SafetyConfig(accel_v=3.0)  # at top speed in a fraction of a second of real time
FAST_PROFILE = SpeedProfileConfig(jerk=10.0)  # ... the start, that is: stops keep 0.5 m/s^2
PROFILE = SpeedProfileConfig()
EPS = 1e-9
GO = Command(10.0, 0.0, "go")


def tracking(**sensors) -> SafetyInputs:
    return SafetyInputs(True, LocalizerState.TRACKING, sensors=SensorChecks(**sensors))


def fast_driver(robot: RecordingRobot) -> SafeDriver:
    return SafeDriver(robot, SafetyLayer(FAST, FAST_PROFILE))


def at_speed(driver: SafeDriver, seconds: float = 1.0) -> None:
    """Drive with fresh frames on the real clock until the robot is at top speed."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        driver.drive(GO, tracking(), time.monotonic())
        time.sleep(0.02)
    assert driver.safety.last_command.v == FAST.v_max


def test_close_ramps_by_the_speed_profile_then_sends_the_final_stop():
    robot = RecordingRobot()
    driver = fast_driver(robot)
    at_speed(driver)
    before = len(robot.sent)
    driver.close()
    ramp = robot.sent[before - 1 :]
    assert ramp[-1].kind == "stop" and ramp[-2].v == 0.0 and len(ramp) > 4  # a ramp, never one step
    assert pair_steps(robot.sent, FAST) == []
    cap = PROFILE.decel_max * CFG.max_dt_s
    assert all(a.v - b.v <= cap + EPS for a, b in zip(ramp, ramp[1:], strict=False))


def test_the_first_watchdog_command_after_a_stall_is_no_step():
    robot = RecordingRobot()
    driver = fast_driver(robot)
    driver.start_watchdog(time.monotonic)
    at_speed(driver)
    before = len(robot.sent)
    time.sleep(2.6)  # the loop hangs: nobody calls drive
    stalled = robot.sent[before - 1 :]
    assert stalled[-1].v == 0.0 and stalled[1].reason == "stale"
    # the robot still runs the last command when the watchdog steps in: it ramps from there
    cap = PROFILE.decel_max * CFG.max_dt_s
    assert stalled[0].v - stalled[1].v <= cap + EPS and len(stalled) > 4
    assert pair_steps(robot.sent, FAST) == []
    driver.close()


class FlakyRobot(RecordingRobot):
    """Raises on every other command: a link that fails now and then."""

    def __init__(self) -> None:
        super().__init__()
        self.calls = 0
        self.failing = False

    def send(self, cmd: Command) -> None:
        self.calls += 1
        if self.failing and self.calls % 2 == 0:
            raise ConnectionError("link hiccup")
        super().send(cmd)


def test_the_watchdog_survives_a_robot_that_raises():
    robot = FlakyRobot()
    driver = fast_driver(robot)
    driver.start_watchdog(time.monotonic)
    at_speed(driver)
    robot.failing = True
    time.sleep(2.6)  # stalled loop, half the watchdog's commands raise
    assert driver._watchdog is not None and driver._watchdog.is_alive()
    assert robot.sent[-1].v == 0.0 and robot.sent[-1].reason == "stale"
    driver.close()


def test_the_watchdog_polls_the_estop_while_the_loop_is_stuck():
    robot = RecordingRobot()
    driver = fast_driver(robot)
    pressed = threading.Event()
    driver.start_watchdog(time.monotonic, estop_requested=pressed.is_set)
    at_speed(driver)
    driver.drive(GO, tracking(), time.monotonic())  # the loop's last tick before it hangs
    before = len(robot.sent)
    pressed.set()  # the traveller presses x while the main thread is stuck in a frame
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline and not any(s.kind == "stop" for s in robot.sent[before:]):
        time.sleep(0.01)
    after = robot.sent[before:]
    assert after and after[0].kind == "stop"  # zero at once, the first thing sent
    assert driver.safety.estopped
    driver.close()


def test_a_frame_judged_by_its_capture_stamp():
    by_capture, by_arrival = SafetyLayer(CFG), SafetyLayer(CFG)
    events = []
    for i in range(70):
        now = 0.1 * i
        late = now - 0.5 if i >= 40 else None  # from 4 s on, each frame arrives 0.5 s after capture
        events += by_capture.apply(GO, tracking(captured_at=late), now).events
        by_arrival.apply(GO, tracking(), now)
    assert events == ["stale"] and by_capture.last_command.v == 0.0  # as stale as no frame at all
    assert by_arrival.last_command.v > 0.5


def test_stale_odometry_stops_like_a_stale_frame():
    layer = SafetyLayer(CFG)
    t = 0.0
    for i in range(30):
        t = 0.1 * i
        layer.apply(GO, tracking(odometry_fresh=True), t)
    moving = layer.last_command.v
    events, speeds = [], []
    for i in range(1, 35):
        d = layer.apply(GO, tracking(odometry_fresh=False), t + 0.1 * i)
        events += d.events
        speeds.append(d.command.v)
    assert moving > 0.5 and events == ["stale_odometry"] and speeds[-1] == 0.0
    assert speeds[1] == moving  # held until the odometry is stale_after_s old, as a frame is
    back = [layer.apply(GO, tracking(odometry_fresh=True), t + 3.5 + 0.1 * i).command.v for i in range(5)]
    assert back[-1] > 0.0  # fresh odometry again: it goes on, ramping from zero


def test_a_frame_without_the_depth_it_needs_stops_the_robot():
    layer = SafetyLayer(CFG)
    for i in range(30):
        layer.apply(GO, tracking(depth_present=True), 0.1 * i)
    d = layer.apply(GO, tracking(depth_present=False), 3.0)
    assert d.events == ("no_depth",) and d.stopping
    speeds = [layer.apply(GO, tracking(depth_present=False), 3.0 + 0.1 * i).command.v for i in range(1, 30)]
    assert speeds[-1] == 0.0
    steps = zip([d.command.v, *speeds], speeds, strict=False)
    assert all(a - b <= PROFILE.decel_max * 0.1 + EPS for a, b in steps)


def test_long_ticks_slow_the_robot_smoothly_and_are_said_once():
    layer = SafetyLayer(CFG)
    layer.expect_ticks(0.1)
    t, speeds, events = 0.0, [], []
    for dt in [0.1] * 30 + [0.15, 0.2, 0.25] + [0.31] * 20 + [0.1] * 40:
        t += dt
        d = layer.apply(GO, tracking(), t)
        speeds.append(d.command.v)
        events += d.events
    assert events.count("slow_loop") == 1 and "stale" not in events
    low = speeds.index(min(speeds[30:53]), 30)
    assert speeds[low] < 0.1 and speeds[-1] > 0.99 * CFG.v_max  # slowed to a crawl under load, then back
    assert all(a >= b for a, b in zip(speeds[29:low], speeds[30 : low + 1], strict=False))  # down, no saw
    assert all(a <= b for a, b in zip(speeds[low + 1 : -1], speeds[low + 2 :], strict=False))  # then up


def test_without_expected_ticks_the_layer_never_scales_the_speed():
    """The simulator ticks at its own rate on simulated time: no slowdown there."""
    layer = SafetyLayer(CFG)
    speeds = [layer.apply(GO, tracking(), 0.25 * i).command.v for i in range(40)]
    assert speeds[-1] == CFG.v_max
