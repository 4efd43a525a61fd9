"""One tick, one event stream: the loop's telemetry, rerun file, row sinks and speech agree by tick."""

from __future__ import annotations

import io
import json
import re

import pytest
from test_repeat_loop import Script, camera

from guidenav.repeat.loop import LoopConfig, RepeatLoop
from guidenav.repeat.telemetry import TelemetryWriter
from guidenav.traveller.announcer import TextAnnouncer
from guidenav.traveller.commands import TravellerCommand, TravellerControl
from repeat_fakes import frame, make_pipeline


class Rows:
    """A row sink, as the DDS state and event publishers are."""

    def __init__(self) -> None:
        self.rows: list[dict] = []

    def write(self, record: dict) -> None:
        self.rows.append(record)

    def close(self) -> None:
        """Nothing to release."""


def _rerun_by_tick(path) -> dict[str, dict[int, object]]:
    from rerun.chunk import RrdReader

    out: dict[str, dict[int, object]] = {"/command/v": {}, "/events": {}, "wall_time": {}}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path not in ("/command/v", "/events"):
            continue
        columns = chunk.to_record_batch().to_pydict()
        value = "Scalars:scalars" if chunk.entity_path == "/command/v" else "TextLog:text"
        for k, tick in enumerate(columns["tick"]):
            out[chunk.entity_path][tick] = columns[value][k][0]
            if chunk.entity_path == "/command/v":
                out["wall_time"][tick] = columns["wall_time"][k].timestamp()
    return out


def test_every_record_of_a_tick_has_its_number_stamp_and_events(tmp_path):
    pytest.importorskip("rerun")
    from guidenav.repeat.rerun_log import RerunLogger

    pipe, _ = make_pipeline()
    stream = io.StringIO()
    telemetry = TelemetryWriter(tmp_path / "run.jsonl")
    rerun = RerunLogger(tmp_path / "run.rrd", [frame(i, 0.0).image for i in range(10)])
    sink = Rows()
    plan = {5: TravellerCommand.PAUSE, 9: TravellerCommand.RESUME, 20: TravellerCommand.STOP}
    RepeatLoop(
        pipe,
        camera(10_000, fps=100.0),
        TextAnnouncer(stream=stream),
        TravellerControl([Script(plan)], wait_for_start=False),
        LoopConfig(rate_hz=50.0),
        telemetry,
        rerun,
        sinks=[sink],
        out=io.StringIO(),
    ).run()
    telemetry.close()
    rerun.close()
    rows = [json.loads(line) for line in (tmp_path / "run.jsonl").read_text().splitlines()]
    assert [r["tick"] for r in rows] == list(range(1, len(rows) + 1))
    assert sink.rows == rows  # the DDS publishers get the very rows the file has
    logged = _rerun_by_tick(tmp_path / "run.rrd")
    assert sorted(logged["/command/v"]) == [r["tick"] for r in rows]  # no tick off by one
    for r in rows:
        assert logged["/command/v"][r["tick"]] == pytest.approx(r["cmd_v_mps"], abs=1e-6)
        assert logged["wall_time"][r["tick"]] == pytest.approx(r["wall_time_s"], abs=1e-5)
        assert logged["/events"].get(r["tick"], "") == r["events"]
    events = [e for r in rows for e in r["events"].split(";") if e]
    assert events[:2] == ["started", "no_deadman"] and rows[0]["events"] == "started;no_deadman"
    assert "paused" in events and "resumed" in events and rows[-1]["events"].endswith("finished")
    assert re.findall(r"\[([^\]]+)\]", stream.getvalue()) == events  # the speech log says the same
