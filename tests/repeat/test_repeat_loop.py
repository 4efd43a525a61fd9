"""The live loop: latest frame wins, traveller commands, exit paths that leave the robot stopped."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

from guidenav.repeat.loop import LatestFrameSlot, LoopConfig, RepeatLoop
from guidenav.repeat.telemetry import TelemetryWriter
from guidenav.traveller.announcer import TextAnnouncer
from guidenav.traveller.commands import TravellerCommand, TravellerControl, parse_command
from repeat_fakes import frame, make_pipeline


def test_latest_frame_wins_and_nothing_queues():
    slot = LatestFrameSlot()
    for i in range(5):
        slot.put(frame(i, 0.1 * i))
    assert slot.take().index == 4 and slot.take() is None
    assert slot.received == 5 and slot.dropped == 4


class Script:
    """A command source that releases scripted commands at given tick counts of a loop (the
    loop's own polls: the safety watchdog's thread, which polls for the e-stop, gets nothing)."""

    def __init__(self, plan):
        self.plan = dict(plan)
        self.polls = 0

    def poll(self):
        if threading.current_thread() is not threading.main_thread():
            return []
        self.polls += 1
        cmd = self.plan.pop(self.polls, None)
        return [cmd] if cmd else []

    def close(self):
        pass


def run_loop(frames, plan=(), rate=50.0, max_seconds=None, telemetry=None, wait_for_start=False):
    pipe, robot = make_pipeline()
    said = TextAnnouncer(stream=io.StringIO())
    traveller = TravellerControl([Script(plan)], wait_for_start=wait_for_start)
    loop = RepeatLoop(
        pipe,
        frames,
        said,
        traveller,
        LoopConfig(rate_hz=rate, max_seconds=max_seconds),
        telemetry,
        out=io.StringIO(),
    )
    report = loop.run()
    return report, robot, said


def camera(n, fps=200.0):
    """A camera faster than the control loop."""
    for i in range(n):
        time.sleep(1.0 / fps)
        yield frame(i, i / fps)


def test_a_camera_faster_than_the_loop_drops_frames_instead_of_queueing():
    report, robot, _ = run_loop(camera(200), rate=20.0)
    assert report.exit_reason == "end of source"
    assert report.frames_dropped > 0 and report.frames_processed < report.frames_received
    assert report.frames_processed + report.frames_dropped <= report.frames_received
    assert robot.recent[-1][0] == "stop"


def test_pause_resume_and_stop_from_a_command_source(tmp_path):
    telemetry = TelemetryWriter(tmp_path / "t.jsonl")
    plan = {80: TravellerCommand.PAUSE, 200: TravellerCommand.RESUME, 230: TravellerCommand.STOP}
    report, robot, said = run_loop(camera(10_000, fps=60.0), plan, telemetry=telemetry)
    telemetry.close()
    records = [json.loads(line) for line in (tmp_path / "t.jsonl").read_text().splitlines()]
    assert report.exit_reason == "stopped by the traveller"
    assert said.said[:4] == ["started", "no_deadman", "paused", "resumed"] and said.said[-1] == "finished"
    speeds = [r["cmd_v_mps"] for r in records]
    assert max(speeds[:79]) > 0.2  # moving before the pause (the start is jerk-limited)
    assert speeds[198] < max(speeds[:79])  # slowed during the pause
    assert speeds[-1] == 0.0 and robot.recent[-1][0] == "stop"
    wanted = {"node", "confidence", "state", "pose_x_m", "cmd_v_mps", "ms_total"}
    assert all(set(r) >= wanted for r in records)


def test_estop_latches_until_reset_and_resume():
    plan = {
        20: TravellerCommand.ESTOP,
        40: TravellerCommand.RESUME,
        50: TravellerCommand.RESET,
        60: TravellerCommand.RESUME,
        100: TravellerCommand.STOP,
    }
    pipe, robot = make_pipeline()
    said = TextAnnouncer(stream=io.StringIO())
    speeds = []
    traveller = TravellerControl([Script(plan)], wait_for_start=False)
    loop = RepeatLoop(
        pipe, camera(10_000, fps=60.0), said, traveller, LoopConfig(rate_hz=50.0), out=io.StringIO()
    )
    original = loop._tick

    def record(hold):
        result = original(hold)
        speeds.append(result.command.v)
        return result

    loop._tick = record
    loop.run()
    assert speeds[19] == 0.0 and all(v == 0.0 for v in speeds[19:50])  # resume alone does not clear it
    assert max(speeds[60:99]) > 0.0
    assert "estop" in said.said


def test_wait_for_start_stands_until_started():
    plan = {25: TravellerCommand.START, 60: TravellerCommand.STOP}
    pipe, robot = make_pipeline()
    said = TextAnnouncer(stream=io.StringIO())
    loop = RepeatLoop(
        pipe,
        camera(10_000, fps=60.0),
        said,
        TravellerControl([Script(plan)], wait_for_start=True),
        LoopConfig(rate_hz=50.0),
        out=io.StringIO(),
    )
    loop.run()
    sent = [cmd.v for kind, cmd in robot.recent if kind == "send"]
    assert all(v == 0.0 for v in sent[:24]) and max(sent[25:59]) > 0.0
    assert said.said[:3] == ["waiting_for_start", "no_deadman", "started"]


def test_waiting_for_start_is_the_default():
    pipe, robot = make_pipeline()
    RepeatLoop(
        pipe,
        camera(10_000, fps=60.0),
        TextAnnouncer(stream=io.StringIO()),
        TravellerControl([Script({30: TravellerCommand.STOP})]),
        LoopConfig(rate_hz=50.0),
        out=io.StringIO(),
    ).run()
    assert all(cmd.v == 0.0 for _, cmd in robot.recent)


def test_time_limit_winds_down_to_rest():
    report, robot, _ = run_loop(camera(10_000, fps=60.0), max_seconds=0.5)
    assert report.exit_reason == "time limit"
    sent = [cmd for kind, cmd in robot.recent if kind == "send"]
    assert sent[-1].v == 0.0 and robot.recent[-1][0] == "stop"


def test_stage_percentiles_are_printed_at_exit():
    pipe, _ = make_pipeline()
    out = io.StringIO()
    RepeatLoop(
        pipe,
        camera(20, fps=100.0),
        TextAnnouncer(stream=io.StringIO()),
        TravellerControl([], wait_for_start=False),
        LoopConfig(rate_hz=50.0),
        out=out,
    ).run()
    text = out.getvalue()
    assert "p50 ms" in text and "p95 ms" in text and "descriptor" in text and "total" in text


def test_parse_command():
    assert parse_command(" Pause ") == TravellerCommand.PAUSE


def test_rerun_recording_is_saved_to_a_file(tmp_path):
    from guidenav.repeat.rerun_log import RerunLogger

    pipe, _ = make_pipeline()
    path = tmp_path / "run.rrd"
    keyframes = [frame(i, 0.0).image for i in range(10)]
    rerun = RerunLogger(path, keyframes)
    report = RepeatLoop(
        pipe,
        camera(15, fps=100.0),
        TextAnnouncer(stream=io.StringIO()),
        TravellerControl([], wait_for_start=False),
        LoopConfig(rate_hz=50.0),
        rerun=rerun,
        out=io.StringIO(),
    ).run()
    rerun.close()
    assert report.frames_processed > 0 and path.stat().st_size > 1000
    binary = Path(sys.executable).with_name("rerun")
    if binary.is_file():  # rerun's own reader accepts the file
        verified = subprocess.run([str(binary), "rrd", "verify", str(path)], capture_output=True, text=True)
        assert verified.returncode == 0, verified.stderr


def test_rerun_logs_jpegs_and_a_keyframe_only_when_the_subgoal_changes(tmp_path):
    from guidenav.repeat.rerun_log import RerunLogger
    from guidenav.repeat.result import TickStamp

    pipe, _ = make_pipeline()
    keyframes = [frame(i, 0.0).image for i in range(10)]
    rerun = RerunLogger(tmp_path / "run.rrd", keyframes)
    logged = []
    rerun._stream.log = lambda path, value: logged.append((path, type(value).__name__))
    for k in range(6):
        result = pipe.step(frame(k, 0.1 * k), 0.1 * k)
        rerun.log(TickStamp(k + 1, 0.1 * k, 1.8e9 + 0.1 * k), frame(k, 0.1 * k).image, result, result.events)
    images = [kind for path, kind in logged if path.startswith("camera/")]
    assert set(images) == {"EncodedImage"}
    subgoals = [path for path, _ in logged if path == "camera/subgoal"]
    assert 1 <= len(subgoals) < 6  # one per change of subgoal, not one per frame


def test_a_frame_stuck_in_the_pose_stage_does_not_keep_the_robot_moving():
    pipe, robot = make_pipeline()
    original = pipe.pose_estimator.estimate
    calls = {"n": 0}

    def stuck_once(image, index, scale_hint_m=None):
        calls["n"] += 1
        if calls["n"] == 60:
            time.sleep(3.0)  # a hiccup longer than the watchdog allows and than the profile's stop
        return original(image, index, scale_hint_m)

    pipe.pose_estimator.estimate = stuck_once
    RepeatLoop(
        pipe,
        camera(10_000, fps=60.0),
        TextAnnouncer(stream=io.StringIO()),
        TravellerControl([Script({100: TravellerCommand.STOP})], wait_for_start=False),
        LoopConfig(rate_hz=50.0),
        out=io.StringIO(),
    ).run()
    reasons = [cmd.reason for _, cmd in robot.recent]
    stale = [cmd for _, cmd in robot.recent if cmd.reason == "stale"]
    assert stale and stale[-1].v == 0.0 and "stale" in reasons
