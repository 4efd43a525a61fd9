"""Per-tick telemetry (JSONL) and per-stage latency statistics.

One flat JSON object per control tick (``TelemetryRow``, documented field by field in
``docs/TELEMETRY.md``), so that ``pandas.read_json(path, lines=True)`` gives typed columns and a
run can be joined with its bag, its rerun recording and its DDS state and events: every row has
the tick's number and stamps (``TickStamp``, the same in every record of the tick) and the
source's stamp of the frame it used. Units are in the
names (``_m``, ``_rad``, ``_mps``, ``_radps``, ``_s``, ``_ms``). A number that is not finite is
written as null (JSON has no NaN). Lines are flushed in batches; ``close`` flushes the rest.
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np

from guidenav.output_paths import OutputFile, RunFiles
from guidenav.repeat.result import STAGES, StepResult, TickStamp
from guidenav.types import Frame


def _num(x: float | None) -> float | None:
    """JSON has no NaN: a non-finite number is written as null."""
    return round(float(x), 6) if x is not None and math.isfinite(x) else None


@dataclass(frozen=True)
class TelemetryRow:
    """One control tick: the columns of the telemetry file (docs/TELEMETRY.md)."""

    tick: int
    wall_time_s: float
    monotonic_s: float | None
    frame_index: int | None
    frame_stamp_s: float | None
    fresh: bool
    paused: bool
    state: str | None
    node: int | None
    subgoal: int | None
    confidence: float | None
    goal_reached: bool
    route_fix: str | None
    route_along_m: float | None
    route_lateral_m: float | None
    route_heading_rad: float | None
    pose_valid: bool | None
    pose_x_m: float | None
    pose_y_m: float | None
    pose_yaw_rad: float | None
    pose_scale: str | None
    pose_inliers: int | None
    pose_reason: str | None
    cmd_v_mps: float | None
    cmd_w_radps: float | None
    cmd_reason: str
    yaw_ahead_rad: float | None
    events: str
    ms_descriptor: float | None
    ms_localizer: float | None
    ms_pose: float | None
    ms_control: float | None
    ms_total: float | None


def pandas_dtypes() -> dict[str, str]:
    """The column types of ``TelemetryRow`` for ``pandas.read_json(path, lines=True, dtype=...)``:
    pandas' own inference turns a float column whose values are whole into int64, and an int
    column with nulls into float64; nullable dtypes keep each column what the field is."""
    nullable = {int: "Int64", float: "Float64", bool: "boolean", str: "string"}
    out = {}
    for name, hint in typing.get_type_hints(TelemetryRow).items():
        base = next(a for a in (*typing.get_args(hint), hint) if a in nullable)
        out[name] = nullable[base]
    return out


def step_record(
    stamp: TickStamp,
    result: StepResult,
    frame: Frame | None = None,
    paused: bool = False,
    events: tuple[str, ...] | None = None,
) -> dict:
    """The telemetry row of one tick, as the dict that is written (``TelemetryRow``'s fields).

    ``events``: the tick's events as the loop reports them to every sink (its own, such as
    ``started``, and the pipeline's); None: the pipeline's alone."""
    belief, pose, cmd, route = result.belief, result.pose, result.command, result.route
    estimate = pose.pose if pose is not None else None
    row = TelemetryRow(
        tick=stamp.tick,
        wall_time_s=round(stamp.wall_time_s, 6),
        monotonic_s=_num(stamp.monotonic_s),
        frame_index=result.frame_index if result.fresh else None,
        frame_stamp_s=_num(frame.timestamp) if frame is not None else None,
        fresh=result.fresh,
        paused=paused,
        state=belief.state.value if belief else None,
        node=belief.node if belief else None,
        subgoal=belief.subgoal if belief else None,
        confidence=_num(belief.confidence) if belief else None,
        goal_reached=bool(belief.goal_reached) if belief else False,
        route_fix=route.measurement if route is not None else None,
        route_along_m=_num(route.projection.along_m) if route is not None else None,
        route_lateral_m=_num(route.projection.lateral_m) if route is not None else None,
        route_heading_rad=_num(route.projection.heading_rad) if route is not None else None,
        pose_valid=pose.valid if pose is not None else None,
        pose_x_m=_num(estimate.x) if estimate else None,
        pose_y_m=_num(estimate.y) if estimate else None,
        pose_yaw_rad=_num(estimate.yaw) if estimate else None,
        pose_scale=pose.scale_source.value if pose is not None else None,
        pose_inliers=pose.inliers if pose is not None else None,
        pose_reason=pose.reason if pose is not None else None,
        cmd_v_mps=_num(cmd.v),
        cmd_w_radps=_num(cmd.w),
        cmd_reason=result.cause or cmd.reason,
        yaw_ahead_rad=_num(result.yaw_ahead_rad),
        events=";".join(result.events if events is None else events),
        **{f"ms_{stage}": _num(result.timings_ms.get(stage)) for stage in STAGES},
    )
    return dataclasses.asdict(row)


class TelemetryWriter:
    """One JSON line per tick, at the output's final name (``OutputFile.open_stream``: a killed
    run leaves its telemetry). A bare path is claimed here: never a map, never an existing file."""

    def __init__(self, path: str | Path | OutputFile, flush_every: int = 10) -> None:
        out = path if isinstance(path, OutputFile) else RunFiles().output(path, "--telemetry")
        self.path = out.path
        self._file: IO[str] | None = out.open_stream()
        self._flush_every = max(1, flush_every)
        self._count = 0

    def write(self, record: dict) -> None:
        if self._file is None:
            return
        self._file.write(json.dumps(record) + "\n")
        self._count += 1
        if self._count % self._flush_every == 0:
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


class StageStats:
    """Collects per-stage milliseconds of the ticks that processed a frame."""

    def __init__(self) -> None:
        self._samples: dict[str, list[float]] = {k: [] for k in STAGES}

    def add(self, timings_ms: dict[str, float]) -> None:
        for key, value in timings_ms.items():
            if math.isfinite(value):
                self._samples.setdefault(key, []).append(value)

    @property
    def count(self) -> int:
        return len(self._samples.get("total", []))

    def summary(self) -> dict[str, dict[str, float]]:
        """``{stage: {"p50_ms", "p95_ms", "mean_ms", "n"}}`` over the collected samples."""
        out = {}
        for key, values in self._samples.items():
            if values:
                arr = np.asarray(values)
                out[key] = {
                    "p50_ms": float(np.percentile(arr, 50)),
                    "p95_ms": float(np.percentile(arr, 95)),
                    "mean_ms": float(arr.mean()),
                    "n": int(arr.size),
                }
        return out

    def table(self) -> str:
        rows = [f"{'stage':<12}{'p50 ms':>9}{'p95 ms':>9}{'n':>7}"]
        for key, s in self.summary().items():
            rows.append(f"{key:<12}{s['p50_ms']:>9.2f}{s['p95_ms']:>9.2f}{s['n']:>7d}")
        return "\n".join(rows)
