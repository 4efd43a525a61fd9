"""A real repeat over loopback DDS: its records agree by tick, and its columns mean what the doc says.

A short route is taught in the simulator (in a process of its own: MuJoCo's GL context stays out
of this one), then ``experiments/join_check.py`` repeats it from the teach bag with ``--robot ros2
--dds-traveller``, reads the topics as a foreign node and joins the telemetry, the rerun file, the
DDS state and events, ``/rosout`` and the speech log by tick. The telemetry it kept is then held
against docs/TELEMETRY.md, column by column.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds")
pytest.importorskip("rerun")
pytest.importorskip("mujoco")

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "TELEMETRY.md"
TEACH = """
import sys
from pathlib import Path
from guidenav.eval.closed_loop.scenario import ScenarioConfig, teach_route
from guidenav.sim.world import TownConfig
config = ScenarioConfig(town=TownConfig(blocks=3, block_m=12.0), route_length_m=20.0, min_turns=1)
taught, _ = teach_route(config, Path(sys.argv[1]), "short", seed=3, progress=False)
print(taught.map_path, taught.route_name, taught.teach_run.bag)
"""
SECONDS = 8.0  # of the repeat: a few hundred metres would teach nothing more


@pytest.fixture(scope="module")
def repeat_run(tmp_path_factory):
    work = tmp_path_factory.mktemp("records")
    taught = subprocess.run(
        [sys.executable, "-c", TEACH, str(work)], capture_output=True, text=True, timeout=300
    )
    assert taught.returncode == 0, taught.stderr[-2000:]
    map_path, route, bag = taught.stdout.split()[-3:]
    domain = 60 + os.getpid() % 40  # clear of the ros2 tests' 100..219 and the Go2's 220..231
    kept = work / "run"
    check = subprocess.run(
        [
            sys.executable,
            str(ROOT / "experiments" / "join_check.py"),
            "--map",
            map_path,
            "--route",
            route,
            "--source",
            f"bag:{bag}#/camera/image_raw",
            "--odom-topic",
            "/odom",
            "--seconds",
            f"{SECONDS:g}",
            "--set",
            "safety.path.mode=off",
            "--domain-id",
            str(domain),
            "--keep",
            str(kept),
            "--json",
            str(work / "join.json"),
        ],  # fmt: skip
        capture_output=True,
        text=True,
        timeout=300,
    )
    summary = json.loads((work / "join.json").read_text()) if (work / "join.json").is_file() else None
    rows = [json.loads(line) for line in (kept / "run.jsonl").read_text().splitlines()] if summary else []
    return check, summary, rows


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_every_row_and_event_is_in_every_record(repeat_run):
    check, summary, rows = repeat_run
    assert check.returncode == 0 and summary is not None, check.stdout + check.stderr[-2000:]
    assert summary["mismatches"] == 0, summary["mismatches_first"]
    assert summary["rows"] == {"telemetry": len(rows), "rerun": len(rows), "dds_state": len(rows)}
    events = summary["events"]
    told = len(events["telemetry"])
    assert told == events["rerun"] == events["dds"] == events["rosout"] == events["speech_log"]
    assert events["telemetry"][0] == [1, "started"] and events["telemetry"][-1] == [len(rows), "finished"]
    assert summary["rosout_messages"] >= told and summary["cmd_vel_messages"] >= len(rows)


def documented() -> dict[str, str]:
    """Each column of docs/TELEMETRY.md's table and its meaning."""
    out = {}
    for line in DOC.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("| ") and len(cells) == 4 and cells[0] not in ("field", "---"):
            out[cells[0]] = cells[3]
    return out


def _increasing(values, strictly: bool = True) -> bool:
    return all(b > a if strictly else b >= a for a, b in zip(values, values[1:], strict=False))


def _progress(values, most: float = math.inf) -> bool:
    """The robot got on: the known values rise from the first to the last, within [0, most]."""
    known = [v for v in values if v is not None]
    return bool(known) and 0.0 <= known[0] < known[-1] <= most


def _kinds(text: str) -> list[str]:
    """The names a meaning cell lists (``cue:turn:left:5`` -> ``cue``, ``robot_hold:REASON`` ->
    ``robot_hold``)."""
    for mark in ",;()":
        text = text.replace(mark, " ")
    return [word.split(":")[0] for word in text.split()]


def _fresh(rows):
    return [r for r in rows if r["fresh"]]


MS = ("ms_descriptor", "ms_localizer", "ms_pose", "ms_control")
# What each documented column says, held against the rows of the run.
CHECKS = {
    "tick": lambda rows, doc: [r["tick"] for r in rows] == list(range(1, len(rows) + 1)),
    "wall_time_s": lambda rows, doc: (
        rows[0]["wall_time_s"] > 1.6e9
        and all(
            abs((b["wall_time_s"] - a["wall_time_s"]) - (b["monotonic_s"] - a["monotonic_s"])) < 0.2
            for a, b in zip(rows, rows[1:], strict=False)
        )
    ),  # taken with the tick's monotonic clock, not whenever the row was written
    "monotonic_s": lambda rows, doc: _increasing([r["monotonic_s"] for r in rows]),
    "frame_index": lambda rows, doc: (
        all((r["frame_index"] is not None) == r["fresh"] for r in rows)
        and _increasing([r["frame_index"] for r in _fresh(rows)])
    ),
    "frame_stamp_s": lambda rows, doc: _increasing([r["frame_stamp_s"] for r in _fresh(rows)]),
    "fresh": lambda rows, doc: len(_fresh(rows)) > len(rows) / 2,
    # no traveller paused it: only the wind-down after the time limit holds the robot
    "paused": lambda rows, doc: (
        [r["paused"] for r in rows] == sorted(r["paused"] for r in rows) and rows[-1]["paused"]
    ),
    "state": lambda rows, doc: (
        {r["state"] for r in rows if r["state"]} <= set(_kinds(doc))
        and [r["state"] for r in rows].count("TRACKING") > len(rows) / 2
    ),
    "node": lambda rows, doc: _progress([r["node"] for r in rows]),
    "subgoal": lambda rows, doc: all(
        abs(r["subgoal"] - r["node"]) <= 5 for r in rows if r["subgoal"] is not None and r["node"] is not None
    ),
    "confidence": lambda rows, doc: all(
        0.0 <= r["confidence"] <= 1.0 for r in rows if r["confidence"] is not None
    ),
    "goal_reached": lambda rows, doc: not any(r["goal_reached"] for r in rows),  # 8 s of a 20 m route
    "route_fix": lambda rows, doc: (
        {r["route_fix"] for r in rows if r["route_fix"]} <= set(_kinds(doc))
        and [r["route_fix"] for r in _fresh(rows)].count("pnp") > len(_fresh(rows)) / 2
    ),
    "route_along_m": lambda rows, doc: _progress([r["route_along_m"] for r in rows], 25.0),
    "route_lateral_m": lambda rows, doc: all(
        abs(r["route_lateral_m"]) < 1.0 for r in rows if r["route_lateral_m"]
    ),
    "route_heading_rad": lambda rows, doc: all(
        abs(r["route_heading_rad"]) < 0.5 for r in rows if r["route_heading_rad"] is not None
    ),
    "pose_valid": lambda rows, doc: all(r["pose_valid"] for r in rows if r["route_fix"] is not None),
    "pose_x_m": lambda rows, doc: all(r["pose_x_m"] > -0.5 for r in rows if r["pose_valid"]),  # ahead
    "pose_y_m": lambda rows, doc: all(math.isfinite(r["pose_y_m"]) for r in rows if r["pose_valid"]),
    "pose_yaw_rad": lambda rows, doc: all(abs(r["pose_yaw_rad"]) <= math.pi for r in rows if r["pose_valid"]),
    "pose_scale": lambda rows, doc: {r["pose_scale"] for r in rows if r["pose_scale"]} <= set(_kinds(doc)),
    "pose_inliers": lambda rows, doc: all(
        (r["pose_inliers"] > 0) == (r["route_fix"] in ("pnp", "two_view")) for r in rows if r["pose_valid"]
    ),
    "pose_reason": lambda rows, doc: all(r["pose_reason"] == "" for r in rows if r["pose_valid"]),
    "cmd_v_mps": lambda rows, doc: (
        all(0.0 <= r["cmd_v_mps"] <= 0.8 + 1e-9 for r in rows)
        and max(r["cmd_v_mps"] for r in rows) > 0.1  # it moved
        and rows[-1]["cmd_v_mps"] == 0.0
    ),
    "cmd_w_radps": lambda rows, doc: all(abs(r["cmd_w_radps"]) <= 0.8 + 1e-9 for r in rows),
    # (which causes come depends on the machine's load: a loaded one runs slow_loop throughout)
    "cmd_reason": lambda rows, doc: {r["cmd_reason"].split(":")[0] for r in rows} <= set(_kinds(doc)),
    "yaw_ahead_rad": lambda rows, doc: all(
        abs(r["yaw_ahead_rad"]) <= math.pi for r in rows if r["yaw_ahead_rad"]
    ),
    "events": lambda rows, doc: (
        {e.split(":")[0] for r in rows for e in r["events"].split(";") if e} <= set(_kinds(doc))
        and rows[0]["events"].startswith("started")
        and rows[-1]["events"] == "finished"
    ),
    **{
        name: lambda rows, doc, name=name: (
            all(r[name] >= 0.0 for r in rows) and all(r["ms_total"] >= r[name] for r in _fresh(rows))
        )
        for name in MS
    },
    "ms_total": lambda rows, doc: all(r["ms_total"] > 0.0 for r in _fresh(rows)),
}


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_each_documented_column_says_what_the_doc_says(repeat_run):
    _, summary, rows = repeat_run
    assert rows, "the repeat kept no telemetry"
    doc = documented()
    assert set(CHECKS) == set(doc)  # a column added to the doc needs its check here
    failed = [name for name, check in CHECKS.items() if not check(rows, doc[name])]
    assert not failed, json.dumps({name: [r[name] for r in rows] for name in failed})
