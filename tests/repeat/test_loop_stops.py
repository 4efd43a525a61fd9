"""How the live loop brings the robot to rest, each way it can end or stop (the exit table of
docs/SAFETY.md), under load, without a heartbeat, and what it refuses at start."""

from __future__ import annotations

import io
import threading
import time

import numpy as np
import pytest

from guidenav.cli import main
from guidenav.control.path_blocked import PathBlockedConfig, PathCheck
from guidenav.errors import GuideNavError
from guidenav.eval.exit_runs import (
    CAUSES,
    PROFILE,
    SAFETY,
    CountingAnnouncer,
    RecordingRobot,
    null_pipeline,
    pair_steps,
    run_exit,
    run_slow_ticks,
)
from guidenav.mounting import CameraMount
from guidenav.repeat.loop import LoopConfig, ProblemAnnouncements, RepeatLoop, deadman_trip_after_s
from guidenav.sources import FrameListSource
from guidenav.traveller.commands import TravellerCommand, TravellerControl
from guidenav.types import CameraIntrinsics, Frame
from repeat_fakes import Queue, make_pipeline
from walk_frames import write_walk


@pytest.mark.parametrize("cause", CAUSES)
def test_every_exit_leaves_the_robot_at_rest_and_only_the_estop_steps(cause):
    run = run_exit(cause)
    assert run.peak_speed_mps > 0.7  # the cause struck at speed
    assert run.last == {"kind": "stop", "v_mps": 0.0, "w_radps": 0.0}
    if cause == "e-stop":
        assert len(run.steps) == 1 and run.steps[0]["to_mps"] == 0.0 and run.steps[0]["from_mps"] > 0.7
    else:
        assert run.steps == [], run.steps  # every pair within the limits over its real time
        assert run.stop_s > 0.1  # a ramp over several commands, not one
    expected = {"camera dies": "stale", "stale odometry": "stale_odometry", "e-stop": "estop"}
    if cause in expected:
        assert run.said.count(expected[cause]) == 1


@pytest.mark.parametrize("tick_s", [0.2, 0.31])
def test_long_ticks_slow_the_robot_without_sawing_and_are_said_once(tick_s):
    run = run_slow_ticks(tick_s)
    problems = [e for e in run.said if e not in ("started", "no_deadman", "finished")]
    assert problems == ["slow_loop"] and run.saw_teeth == 0
    assert max(run.speed_trace_mps) > 0.7  # at speed before the load
    if tick_s >= SAFETY.stale_after_s:
        # as slow as the watchdog's limit: braking by the speed profile over the commands it gets
        slow = run.speed_trace_mps[-10:]
        assert run.speed_at_end_mps < 0.2 and all(b <= a for a, b in zip(slow, slow[1:], strict=False))
    else:
        assert 0.1 < run.speed_at_end_mps < 0.6  # slower in proportion, still going


class Beats:
    """The traveller's handle: a heartbeat on every poll until ``stop_at`` (monotonic)."""

    def __init__(self, stop_at: float) -> None:
        self.stop_at, self.last_beat = stop_at, 0.0

    def poll(self):
        now = time.monotonic()
        if now >= self.stop_at:
            return []
        self.last_beat = now
        return [TravellerCommand.HEARTBEAT]

    def close(self):
        pass


def test_a_lost_heartbeat_stops_the_robot_within_the_set_time_within_the_ramp_limits():
    robot = RecordingRobot()
    # the speed profile's stop from 0.8 m/s takes about 1.7 s: the heartbeat must allow for it
    config = LoopConfig(rate_hz=50.0, max_seconds=4.5, heartbeat_s=2.2)
    beats = Beats(time.monotonic() + 1.5)
    said = CountingAnnouncer()
    trip_after_s = deadman_trip_after_s(config, SAFETY, PROFILE)
    traveller = TravellerControl([beats], wait_for_start=False, heartbeat_s=2.2, trip_after_s=trip_after_s)
    camera = FrameListSource([Frame(np.full((24, 32, 3), 9, np.uint8), 0.0, i) for i in range(250)])
    RepeatLoop(null_pipeline(robot), _paced(camera), said, traveller, config, out=io.StringIO()).run()
    moving = [s for s in robot.sent if s.t <= beats.last_beat]
    stopped = next(s for s in robot.sent if s.t > beats.last_beat and s.v == 0.0)
    assert max(s.v for s in moving) > 0.7
    assert stopped.t - beats.last_beat <= 2.2
    assert pair_steps(robot.sent) == [] and said.said.count("deadman") == 1
    assert all(s.v == 0.0 for s in robot.sent if s.t >= stopped.t)  # paused until resumed
    assert "no_deadman" not in said.said


def _paced(frames, fps=50.0):
    for frame in frames:
        time.sleep(1.0 / fps)
        yield frame


class OldFrames:
    """A camera whose frames reach us 0.5 s after their capture stamp (a monotonic one)."""

    stamp_clock = "monotonic"
    provides_depth = None
    provides_odometry = False

    def __iter__(self):
        for i in range(60):
            time.sleep(0.02)
            yield Frame(np.full((24, 32, 3), 9, np.uint8), time.monotonic() - 0.5, i)


def test_frames_stale_by_their_capture_stamp_never_move_the_robot():
    pipe, robot = make_pipeline()
    said = CountingAnnouncer()
    going = TravellerControl([], wait_for_start=False)
    RepeatLoop(pipe, OldFrames(), said, going, LoopConfig(50.0), out=io.StringIO()).run()
    assert all(cmd.v == 0.0 for _, cmd in robot.recent) and said.said.count("stale") == 1


def _depth_pipeline(mode: str):
    intrinsics = CameraIntrinsics.from_fov(32, 24)
    return make_pipeline(path_check=PathCheck(PathBlockedConfig(mode=mode), intrinsics, CameraMount()))


def test_a_source_without_depth_is_refused_at_start_under_mode_depth():
    pipe, robot = _depth_pipeline("depth")
    frames = FrameListSource([Frame(np.zeros((24, 32, 3), np.uint8), 0.0, 0)])
    loop = RepeatLoop(pipe, frames, CountingAnnouncer(), TravellerControl([]), out=io.StringIO())
    with pytest.raises(GuideNavError, match="supplies no depth.*safety.path.mode=vision") as refused:
        loop.run()
    assert "\n" not in str(refused.value) and len(robot.recent) == 0  # nothing sent, nothing moved


@pytest.fixture(scope="module")
def taught(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("depthless")
    walk = write_walk(tmp / "walk", n=20, width=64, height=48)
    out = tmp / "walk.gnav"
    assert main(["teach", f"folder:{walk}", "--out", str(out), "--route", "r", "--quiet"]) == 0
    return out, walk


def _repeat(taught, *extra: str) -> int:
    out, walk = taught
    args = ["repeat", "--map", str(out), "--route", "r", "--source", f"folder:{walk}", "--fps", "30"]
    return main([*args, "--robot", "null", "--announcer", "none", "--autostart", *extra])


def test_the_cli_refuses_a_depthless_source_under_mode_depth_in_one_line(taught, capsys):
    assert _repeat(taught) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]  # not the progress bar
    assert len(err) == 1 and "supplies no depth" in err[0] and "safety.path.mode=vision" in err[0]
    assert err[0].startswith("guidenav repeat: error: ")
    assert _repeat(taught, "--set", "safety.path.mode=off") == 0  # said in so many words: it runs


def test_depth_frames_missing_from_a_source_that_cannot_say_stop_the_robot():
    pipe, robot = _depth_pipeline("depth")
    said = CountingAnnouncer()
    frames = _paced([Frame(np.full((24, 32, 3), 9, np.uint8), 0.0, i) for i in range(40)])  # declares nothing
    going = TravellerControl([], wait_for_start=False)
    RepeatLoop(pipe, frames, said, going, LoopConfig(50.0), out=io.StringIO()).run()
    assert all(cmd.v == 0.0 for _, cmd in robot.recent) and said.said.count("no_depth") == 1


def test_mode_vision_said_in_so_many_words_runs_without_depth():
    pipe, robot = _depth_pipeline("vision")
    frames = FrameListSource([Frame(np.zeros((24, 32, 3), np.uint8), 0.0, 0)])
    RepeatLoop(pipe, frames, CountingAnnouncer(), TravellerControl([]), out=io.StringIO()).run()


class SlowTimeoutRobot(RecordingRobot):
    command_timeout_s = 0.25


def test_a_loop_slower_than_the_robots_own_timeout_is_refused():
    robot = SlowTimeoutRobot()
    loop = RepeatLoop(null_pipeline(robot), [], CountingAnnouncer(), TravellerControl([]), LoopConfig(3.0))
    with pytest.raises(GuideNavError, match="stops by itself 0.25 s after the last one"):
        loop.run()
    assert robot.sent == []


def test_the_watchdog_thread_hears_the_estop_while_the_loop_is_stuck():
    class Press:
        """The e-stop key, pressed 1.0 s in; the loop is stuck in one frame from 0.8 s to 2.3 s."""

        def __init__(self):
            self.at = time.monotonic() + 1.0
            self.heard_on = None

        def poll(self):
            if self.heard_on is None and time.monotonic() >= self.at:
                self.heard_on = threading.current_thread().name
                return [TravellerCommand.ESTOP]
            return []

        def close(self):
            pass

    robot = RecordingRobot()
    pipe = null_pipeline(robot)
    original, started, back = pipe.pose_estimator.estimate, time.monotonic(), {}

    def stuck(image, index, scale_hint_m=None):
        if not back and time.monotonic() - started >= 0.8:
            time.sleep(1.5)
            back["at"] = time.monotonic()
        return original(image, index, scale_hint_m)

    pipe.pose_estimator.estimate = stuck
    press = Press()
    frames = _paced([Frame(np.full((24, 32, 3), 9, np.uint8), 0.0, i) for i in range(250)])
    traveller = TravellerControl([press], wait_for_start=False)
    RepeatLoop(pipe, frames, CountingAnnouncer(), traveller, LoopConfig(50.0, 2.6), out=io.StringIO()).run()
    assert press.heard_on == "guidenav-safety-watchdog"
    stop = next(s for s in robot.sent if s.kind == "stop")
    assert press.at <= stop.t < back["at"]  # sent while the main thread was still stuck


def test_the_watchdogs_poll_keeps_the_other_commands_for_the_loop():
    queue = Queue(TravellerCommand.PAUSE, TravellerCommand.ESTOP, TravellerCommand.STOP)
    control = TravellerControl([queue], wait_for_start=False)
    assert control.estop_requested() and not control.estop_requested()  # heard once
    assert control.poll() == [TravellerCommand.PAUSE, TravellerCommand.ESTOP, TravellerCommand.STOP]


def test_the_deadman_trips_pauses_and_needs_beats_and_resume():
    clock = {"t": 0.0}
    queue = Queue(TravellerCommand.HEARTBEAT)
    control = TravellerControl(
        [queue], wait_for_start=False, heartbeat_s=1.0, trip_after_s=0.5, clock=lambda: clock["t"]
    )
    control.poll()
    clock["t"] = 0.4
    control.check_deadman()
    assert not control.deadman_tripped and not control.holding
    clock["t"] = 0.6  # no beat for longer than trip_after_s
    control.check_deadman()
    assert control.deadman_tripped and control.holding
    queue.cmds = [TravellerCommand.RESUME]  # resuming without the hold: refused, and said
    assert control.poll() == [] and control.notices == ["no_heartbeat"] and control.holding
    queue.cmds = [TravellerCommand.HEARTBEAT, TravellerCommand.RESUME]
    assert control.poll() == [TravellerCommand.RESUME] and not control.holding and not control.deadman_tripped


def test_without_a_heartbeat_there_is_no_deadman_and_it_is_said():
    said = CountingAnnouncer()
    RepeatLoop(null_pipeline(RecordingRobot()), [], said, TravellerControl([]), out=io.StringIO()).run()
    assert said.said[:2] == ["waiting_for_start", "no_deadman"]


def test_a_problem_that_keeps_coming_back_is_said_once_then_at_a_bounded_rate():
    clock = {"t": 0.0}
    said = CountingAnnouncer()
    say = ProblemAnnouncements(said, reminder_s=10.0, clock=lambda: clock["t"])
    for tick in range(300):  # 30 s of a stop that starts again on every tick
        clock["t"] = 0.1 * tick
        say.announce("stale")
        say.announce("path_clear")  # not a problem: every time
    assert said.said.count("stale") == 3 and said.said.count("path_clear") == 300
