"""``guidenav repeat --robot null`` end to end on a recorded folder, and dying processes leave a stop."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import cv2
import pytest

from guidenav.mapping.store import MapStore
from guidenav.perception.descriptors import DEFAULT_DESCRIPTOR, create_descriptor
from guidenav.sources import open_source
from guidenav.teach.run import teach
from guidenav.teach.selection import DEFAULT_SELECTOR, SELECTORS

GUIDENAV = [sys.executable, "-m", "guidenav.cli"]
# ORB keeps the per-frame cost far below the 100 ms tick even on a loaded 2-core machine and
# needs no torch import: these tests check the loop's pacing and exits, not how fast the
# default XFeat runs (bench/repeat.py measures that).
FAST_POSE = ("--set", "pose.extractor=orb", "--set", "pose.extractor.max_keypoints=500")


def _resized_copy(src: Path, dst: Path, count: int) -> Path:
    dst.mkdir()
    for path in sorted(src.glob("*.png"))[:count]:
        image = cv2.imread(str(path))
        cv2.imwrite(str(dst / path.name), cv2.resize(image, (320, 240), interpolation=cv2.INTER_AREA))
    return dst


@pytest.fixture(scope="module")
def route(tmp_path_factory):
    """A map taught from Nordland summer and the winter folder to repeat it with, both 320x240."""
    from conftest import dataset_or_skip

    data = dataset_or_skip("nordland_640x360_f900-950")
    tmp = tmp_path_factory.mktemp("repeat_cli")
    summer = _resized_copy(data / "summer", tmp / "summer", 51)
    winter = _resized_copy(data / "winter", tmp / "winter", 30)  # 3 s at the folder's 10 fps
    map_path = tmp / "route.gnav"
    with open_source(f"folder:{summer}") as source, MapStore(map_path, create=True) as store:
        teach(
            source,
            create_descriptor(DEFAULT_DESCRIPTOR),
            SELECTORS.create(DEFAULT_SELECTOR),
            store,
            "nordland",
            progress=False,
        )
    return map_path, winter


def _repeat_args(map_path: Path, folder: Path, *extra: str) -> list[str]:
    return [
        *GUIDENAV,
        "repeat",
        "--map",
        str(map_path),
        "--route",
        "nordland",
        "--source",
        f"folder:{folder}",
        "--robot",
        "null",
        "--announcer",
        "text",
        # a recorded folder: no traveller to say start, no depth for the path-blocked stop
        "--autostart",
        "--set",
        "safety.path.mode=off",
        *extra,
    ]


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def test_repeat_on_a_recorded_folder_keeps_its_control_rate(route, tmp_path):
    map_path, winter = route
    telemetry = tmp_path / "run.jsonl"
    proc = subprocess.run(
        _repeat_args(map_path, winter, "--rate", "10", "--telemetry", str(telemetry)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert (
        "repeat: end of source" in proc.stderr or "repeat: arrived" in proc.stderr
    ) and "p95 ms" in proc.stderr
    records = _lines(telemetry)
    fresh = [r for r in records if r["fresh"]]
    span = records[-1]["monotonic_s"] - records[0]["monotonic_s"]
    # 30 frames at the folder's 10 fps are replayed at their own pace (not as fast as possible),
    # and the loop ticked at its rate throughout: loose functional bounds, not a timing test.
    assert span >= 2.4
    assert 0.6 * 10 * span <= len(records) <= 1.2 * 10 * span + 2
    assert len(fresh) >= 20
    assert records[-1]["cmd_v_mps"] == 0.0 and records[-1]["cmd_w_radps"] == 0.0


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_terminated_repeat_sends_a_final_stop(route, tmp_path, sig):
    map_path, winter = route
    log = tmp_path / "commands.jsonl"
    # 2 frames a second: the folder lasts long enough that the signal, not the end of the
    # frames, ends the run even on a loaded machine
    proc = subprocess.Popen(
        _repeat_args(map_path, winter, "--fps", "2", "--set", f"robot.log_path={log}"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        # a test run started in the background inherits SIGINT ignored, and so would the child;
        # the child is meant to be a repeat started from a terminal
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not log.exists() or len(log.read_text().splitlines()) < 5):
            time.sleep(0.1)
        proc.send_signal(sig)
        _, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    commands = _lines(log)
    assert len(commands) >= 5 and commands[-1]["kind"] == "stop" and commands[-1]["v"] == 0.0
    assert "interrupted" in stderr


def test_exiting_without_close_still_sends_a_stop(tmp_path):
    log = tmp_path / "commands.jsonl"
    script = textwrap.dedent(f"""
        from guidenav.control.safety import SafetyInputs
        from guidenav.control.safe_driver import SafeDriver
        from guidenav.robots.null import NullRobot, NullRobotConfig
        from guidenav.types import Command, LocalizerState
        driver = SafeDriver(NullRobot(NullRobotConfig(log_path={str(log)!r})))
        for i in range(5):
            driver.drive(Command(0.5, 0.0), SafetyInputs(True, LocalizerState.TRACKING), 0.1 * i)
    """)
    subprocess.run([sys.executable, "-c", script], check=True, timeout=60)
    commands = _lines(log)
    kinds = [c["kind"] for c in commands]
    # the five commands, the atexit hook's ramp to rest (the speed profile), the final stop
    assert kinds[:5] == ["send"] * 5 and kinds[-1] == "stop" and commands[4]["v"] > 0
    ramp = [c["v"] for c in commands[5:-1]]
    assert len(ramp) >= 2 and ramp[-1] == 0.0
    # it was speeding up: the acceleration fades at the jerk limit first, then the speed falls to zero
    peak = ramp.index(max(ramp))
    assert all(a > b for a, b in zip(ramp[peak:], ramp[peak + 1 :], strict=False))
    assert max(ramp) < commands[4]["v"] + 0.2


def test_a_killed_process_sends_nothing_more(tmp_path):
    """SIGKILL cannot be handled: the robot-side timeout (docs/SAFETY.md) has to stop the robot.

    What is testable on our side: nothing is written after the kill (no helper process or thread
    outlives us sending stale commands).
    """
    log = tmp_path / "commands.jsonl"
    script = textwrap.dedent(f"""
        import time
        from guidenav.control.safety import SafetyInputs
        from guidenav.control.safe_driver import SafeDriver
        from guidenav.robots.null import NullRobot, NullRobotConfig
        from guidenav.types import Command, LocalizerState
        driver = SafeDriver(NullRobot(NullRobotConfig(log_path={str(log)!r})))
        i = 0
        while True:
            driver.drive(Command(0.5, 0.0), SafetyInputs(True, LocalizerState.TRACKING), 0.1 * i)
            i += 1
            time.sleep(0.02)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script])
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not log.exists() or len(log.read_text().splitlines()) < 5):
            time.sleep(0.05)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    size = log.stat().st_size
    time.sleep(0.3)
    commands = _lines(log)
    assert log.stat().st_size == size and commands[-1]["kind"] == "send"


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (("--set", "controller.v_maxx=1"), "unknown setting(s) v_maxx"),
        (("--route", "nowhere"), "nowhere"),
        (("--turns", "sometimes"), "invalid choice: 'sometimes'"),
        (("--turns", "on-command", "--set", "stops.reached_m=0"), "stops.reached_m"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(route, extra, message):
    map_path, winter = route
    proc = subprocess.run(
        [*_repeat_args(map_path, winter), *extra], capture_output=True, text=True, timeout=120
    )
    lines = [line for line in proc.stderr.splitlines() if "error" in line]
    assert proc.returncode == 2 and len(lines) == 1 and message in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
