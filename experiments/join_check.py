"""A repeat's records joined by tick: the telemetry, the rerun file and what a DDS reader heard.

Runs ``guidenav repeat ... --robot ros2 --dds-traveller --telemetry T --rerun R`` over loopback
DDS while a reader of its own (its own copies of the ROS 2 types, as a foreign node has) takes
``/guidenav/state``, ``/guidenav/events``, ``/rosout`` and ``/cmd_vel`` (its subscription is the
base the ros2 robot waits for), then joins the records by tick:

- rows: every telemetry row's tick has one rerun entry (``/command/v``, ``/command/w`` on the
  ``tick`` timeline, its ``wall_time`` stamp) and one DDS state sample (same stamp, command and
  ``cmd_reason``), and neither has a tick the telemetry lacks;
- events: each tick's events are the same in the telemetry's ``events`` column, rerun's
  ``/events``, the DDS event messages and the node's ``/rosout`` lines (by their ``tick``) and, in
  order, the speech log (the text announcer's lines on the repeat's stderr).

    python experiments/join_check.py --map demo_out/routes.gnav --route demo \\
        --source bag:demo_out/demo_teach#/camera/image_raw --odom-topic /odom --seconds 30 --json OUT

It prints a summary and exits 1 on any mismatch (2 on bad input). Everything stays on loopback.
(No ``from __future__ import annotations``: cyclonedds reads the reader's message classes'
annotations at run time, and cannot resolve postponed ones.)
"""

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from guidenav.errors import GuideNavError
from guidenav.output_paths import add_force_flag, claim_for_script
from guidenav.provenance import write_json

LOOPBACK_URI = (
    '<CycloneDDS><Domain Id="any"><General><Interfaces><NetworkInterface name="lo"/></Interfaces>'
    "</General></Domain></CycloneDDS>"
)
# the text announcer's line; not anchored at a line's start: output of the DDS library's own
# (C) threads on the same stream can land mid-line
SPOKEN = re.compile(r"guidenav: \[([^\]]+)\] ")
LOGGED = re.compile(r"^tick (\d+): \[([^\]]+)\] ")  # an event's line on /rosout
SAME_NUMBER = 1e-6  # the telemetry rounds its numbers to 6 decimals
SAME_STAMP_S = 1e-5  # rerun keeps a timestamp in nanoseconds
MISMATCHES_SHOWN = 20


def _reader_types():
    """The ROS 2 messages the reader takes, defined here as a foreign node defines them."""
    from dataclasses import dataclass as idl_dataclass

    import cyclonedds.idl.annotations as annotate
    import cyclonedds.idl.types as t
    from cyclonedds.idl import IdlStruct

    @idl_dataclass
    @annotate.final
    class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
        sec: t.int32
        nanosec: t.uint32

    @idl_dataclass
    @annotate.final
    class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
        data: str

    @idl_dataclass
    @annotate.final
    class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
        x: t.float64
        y: t.float64
        z: t.float64

    @idl_dataclass
    @annotate.final
    class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
        linear: Vector3
        angular: Vector3

    @idl_dataclass
    @annotate.final
    class Log(IdlStruct, typename="rcl_interfaces::msg::dds_::Log_"):
        stamp: Time
        level: t.uint8
        name: str
        msg: str
        file: str
        function: str
        line: t.uint32

    return String, Twist, Log


@dataclass
class DdsHeard:
    states: list[dict] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    rosout: list[dict] = field(default_factory=list)
    twists: int = 0


class DdsReader(threading.Thread):
    """Takes the repeat's topics on ``domain_id`` until ``halt``; what it heard is ``heard``."""

    def __init__(self, domain_id: int) -> None:
        super().__init__(name="join-check-reader", daemon=True)
        os.environ["CYCLONEDDS_URI"] = LOOPBACK_URI  # read when the participant is made
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.qos import Policy, Qos
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        string, twist, log = _reader_types()
        self.participant = DomainParticipant(domain_id)
        every = Policy.History.KeepAll
        reliable = Policy.Reliability.Reliable(1_000_000_000)
        latched = Qos(reliable, Policy.Durability.TransientLocal, every)
        volatile = Qos(reliable, Policy.Durability.Volatile, every)

        def reader(name: str, kind, qos):
            return DataReader(self.participant, Topic(self.participant, name, kind), qos)

        self._state = reader("rt/guidenav/state", string, latched)
        self._events = reader("rt/guidenav/events", string, volatile)
        self._rosout = reader("rt/rosout", log, latched)
        self._cmd_vel = reader("rt/cmd_vel", twist, volatile)
        self._halt = threading.Event()
        self.heard = DdsHeard()

    def _take(self) -> None:
        heard = self.heard
        heard.states += [json.loads(s.data) for s in self._state.take(256) if hasattr(s, "data")]
        heard.events += [json.loads(s.data) for s in self._events.take(256) if hasattr(s, "data")]
        logs = [s for s in self._rosout.take(256) if hasattr(s, "msg")]
        heard.rosout += [{"level": int(s.level), "name": s.name, "msg": s.msg} for s in logs]
        heard.twists += sum(1 for s in self._cmd_vel.take(256) if hasattr(s, "linear"))

    def run(self) -> None:
        while not self._halt.wait(0.02):
            self._take()
        self._take()

    def halt(self) -> None:
        self._halt.set()
        self.join(timeout=5.0)


def run_repeat(
    args, domain_id: int, telemetry: Path, rerun: Path, reader: DdsReader
) -> subprocess.CompletedProcess:
    """The repeat under test, with the reader listening from before it starts."""
    env = {**os.environ, "CYCLONEDDS_URI": LOOPBACK_URI, "ROS_DOMAIN_ID": str(domain_id)}
    command = [
        sys.executable, "-m", "guidenav.cli", "repeat", "--map", args.map, "--route", args.route,
        "--source", args.source, "--robot", "ros2", "--dds-traveller", "--announcer", "text",
        "--autostart", "--max-seconds", f"{args.seconds:g}", "--telemetry", str(telemetry),
        "--rerun", str(rerun), *(["--odom-topic", args.odom_topic] if args.odom_topic else []),
        *[item for setting in args.set for item in ("--set", setting)],
    ]  # fmt: skip
    reader.start()
    try:
        return subprocess.run(command, env=env, capture_output=True, text=True, timeout=args.seconds + 300)
    finally:
        time.sleep(0.5)  # the last samples in flight
        reader.halt()


def read_rerun(path: Path) -> dict[str, dict[int, object]]:
    """``{entity: {tick: value}}`` of the command, events and wall-time stamps in a rerun file."""
    from rerun.chunk import RrdReader

    wanted = {"/command/v": "Scalars:scalars", "/command/w": "Scalars:scalars", "/events": "TextLog:text"}
    out: dict[str, dict[int, object]] = {name: {} for name in (*wanted, "wall_time")}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path not in wanted:
            continue
        columns = chunk.to_record_batch().to_pydict()
        for k, tick in enumerate(columns["tick"]):
            value = columns[wanted[chunk.entity_path]][k]
            out[chunk.entity_path][int(tick)] = value[0] if isinstance(value, list) else value
            if chunk.entity_path == "/command/v" and "wall_time" in columns:
                out["wall_time"][int(tick)] = columns["wall_time"][k].timestamp()
    return out


def _split(events: str | None) -> list[str]:
    return [e for e in (events or "").split(";") if e]


def _differs(a, b, tolerance: float) -> bool:
    if a is None or b is None:
        return a is not b
    return not math.isclose(float(a), float(b), rel_tol=0.0, abs_tol=tolerance)


def join(rows: list[dict], rerun: dict, heard: DdsHeard, spoken: list[str]) -> dict:
    """Every row and event of the telemetry looked up in the other records (see the module)."""
    problems: list[str] = []
    ticks = [r["tick"] for r in rows]
    if ticks != list(range(1, len(rows) + 1)):
        problems.append(f"telemetry ticks are not 1..{len(rows)} in order")
    states = {s["tick"]: s for s in heard.states}
    for source, found in (("rerun", set(rerun["/command/v"])), ("dds state", set(states))):
        extra = sorted(found - set(ticks))
        if extra:
            problems.append(f"{source} has ticks the telemetry lacks: {extra[:10]}")
    dds_events: dict[int, list[str]] = {}
    for message in heard.events:
        dds_events.setdefault(message["tick"], []).append(message["event"])
    extra = sorted(set(dds_events) - set(ticks))
    if extra:
        problems.append(f"dds events at ticks the telemetry lacks: {extra[:10]}")
    rerun_events = {tick: _split(text) for tick, text in rerun["/events"].items()}
    rosout_events: dict[int, list[str]] = {}
    for line in heard.rosout:
        logged = LOGGED.match(line["msg"])
        if logged:
            rosout_events.setdefault(int(logged.group(1)), []).append(logged.group(2))
    for row in rows:
        tick, state = row["tick"], states.get(row["tick"])
        if tick not in rerun["/command/v"]:
            problems.append(f"tick {tick}: no rerun entry")
        else:
            for name, entity in (("cmd_v_mps", "/command/v"), ("cmd_w_radps", "/command/w")):
                theirs = rerun[entity].get(tick)
                if _differs(row[name], theirs, SAME_NUMBER):
                    problems.append(f"tick {tick}: {name} {row[name]} but rerun {entity} {theirs}")
            theirs = rerun["wall_time"].get(tick)
            if _differs(row["wall_time_s"], theirs, SAME_STAMP_S):
                problems.append(f"tick {tick}: wall_time_s {row['wall_time_s']} but rerun {theirs}")
        if state is None:
            problems.append(f"tick {tick}: no DDS state sample")
        else:
            for name in ("cmd_v_mps", "cmd_w_radps", "cmd_reason", "state", "node"):
                if state.get(name) != row[name]:
                    problems.append(f"tick {tick}: {name} {row[name]!r} but DDS state {state.get(name)!r}")
            if state.get("stamp") != row["wall_time_s"]:
                problems.append(f"tick {tick}: wall_time_s {row['wall_time_s']} but DDS {state.get('stamp')}")
        events = _split(row["events"])
        for source, found in (
            ("rerun /events", rerun_events),
            ("DDS events", dds_events),
            ("/rosout", rosout_events),
        ):
            if found.get(tick, []) != events:
                problems.append(f"tick {tick}: events {events} but {source} {found.get(tick, [])}")
    every_event = [e for row in rows for e in _split(row["events"])]
    if spoken != every_event:
        problems.append(f"the speech log said {spoken} but the telemetry's events are {every_event}")
    return {
        "rows": {"telemetry": len(rows), "rerun": len(rerun["/command/v"]), "dds_state": len(states)},
        "events": {
            "telemetry": [[r["tick"], e] for r in rows for e in _split(r["events"])],
            "rerun": sum(len(v) for v in rerun_events.values()),
            "dds": len(heard.events),
            "speech_log": len(spoken),
            "rosout": sum(len(v) for v in rosout_events.values()),
        },
        "rosout_messages": len(heard.rosout),
        "rosout_first": heard.rosout[:5],
        "cmd_vel_messages": heard.twists,
        "mismatches": len(problems),
        "mismatches_first": problems[:MISMATCHES_SHOWN],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--map", required=True, help="map file holding the route")
    parser.add_argument("--route", required=True, help="route name in the map")
    parser.add_argument("--source", required=True, help="the repeat's frame source (bag:DIR#TOPIC)")
    parser.add_argument("--odom-topic", default=None, help="odometry topic of a bag source (/odom)")
    parser.add_argument("--seconds", type=float, default=30.0, help="the repeat's --max-seconds")
    parser.add_argument("--domain-id", type=int, default=58, help="DDS domain of the loopback run")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="repeat's --set")
    parser.add_argument("--json", default=None, help="write the summary here")
    parser.add_argument(
        "--keep",
        default=None,
        metavar="DIR",
        help="keep the telemetry and rerun file in DIR (new)",
    )
    add_force_flag(parser)
    args = parser.parse_args(argv)
    json_out = claim_for_script(parser.prog, args.json, "--json", force=args.force, maps=[args.map])
    try:
        if args.keep and Path(args.keep).exists():
            raise GuideNavError(f"--keep {args.keep} exists; name a new folder")
        if not Path(args.map).is_file():
            raise GuideNavError(f"no map at {args.map}")
        if not (math.isfinite(args.seconds) and 0 < args.seconds <= 3600):
            raise GuideNavError(f"--seconds must be in (0, 3600], got {args.seconds:g}")
        with tempfile.TemporaryDirectory() as scratch:
            folder = Path(args.keep or scratch)
            if args.keep:
                folder.mkdir(parents=True, exist_ok=False)
            telemetry, rerun = folder / "run.jsonl", folder / "run.rrd"
            reader = DdsReader(args.domain_id)
            repeat = run_repeat(args, args.domain_id, telemetry, rerun, reader)
            if repeat.returncode != 0 or not telemetry.is_file():
                raise GuideNavError(f"the repeat failed (exit {repeat.returncode}): {repeat.stderr[-600:]}")
            rows = [json.loads(line) for line in telemetry.read_text().splitlines() if line.strip()]
            summary = join(rows, read_rerun(rerun), reader.heard, SPOKEN.findall(repeat.stderr))
    except GuideNavError as exc:
        print(f"join_check: error: {exc}", file=sys.stderr)
        return 2
    summary = {"command": " ".join(repeat.args), "repeat_stderr_tail": repeat.stderr[-400:], **summary}
    rows_seen, events = summary["rows"], summary["events"]
    print(
        f"rows: telemetry {rows_seen['telemetry']}, rerun {rows_seen['rerun']}, "
        f"DDS state {rows_seen['dds_state']}"
    )
    print(
        f"events: telemetry {len(events['telemetry'])}, rerun {events['rerun']}, DDS {events['dds']}, "
        f"/rosout {events['rosout']}, speech log {events['speech_log']}: {events['telemetry']}"
    )
    print(f"/rosout: {summary['rosout_messages']} messages; /cmd_vel: {summary['cmd_vel_messages']} twists")
    print(f"mismatches: {summary['mismatches']}")
    for problem in summary["mismatches_first"]:
        print(f"  {problem}")
    write_json(json_out, summary)
    return 1 if summary["mismatches"] else 0


if __name__ == "__main__":
    sys.exit(main())
