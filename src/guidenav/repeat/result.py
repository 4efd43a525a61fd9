"""What one tick of the repeat stage gives its callers (the loop, telemetry, the benchmarks)."""

from __future__ import annotations

from dataclasses import dataclass

from guidenav.localization.fine.route_frame import RouteFrameState
from guidenav.localization.fine.route_measurement import MeasurementReport
from guidenav.types import Belief, Command, PoseEstimate

# the timed parts of a tick, as telemetry and the benchmarks report them
STAGES = ("descriptor", "localizer", "pose", "control", "total")


@dataclass(frozen=True)
class TickStamp:
    """The live loop's number and time of one tick, taken once at its start: every record of
    the tick (telemetry, rerun, the DDS state and events) carries these, so they join by tick."""

    tick: int  # from 1
    monotonic_s: float  # the loop's clock (the safety layer's ``now``)
    wall_time_s: float  # Unix epoch: joins with bags and other hosts' logs


@dataclass(frozen=True)
class StepResult:
    """One tick: the command sent, what the stages said, and how long each took."""

    command: Command
    belief: Belief | None
    pose: PoseEstimate | None
    timings_ms: dict[str, float]
    events: tuple[str, ...] = ()
    fresh: bool = False
    frame_index: int | None = None
    yaw_ahead_rad: float = 0.0
    target: int | None = None  # the keyframe whose pose ``pose`` is (the subgoal)
    route: RouteFrameState | None = None  # the fine estimate, on a route with a metric path
    measurement: MeasurementReport | None = None  # what corrected the fine estimate on this frame
    # what limited the command (``repeat.command_cause``): follow, stop_ahead, stale, paused, ...
    cause: str = ""
