"""The live repeat loop: a capture thread, a fixed control rate, telemetry and announcements.

The capture thread reads the frame source as fast as it delivers and keeps only the newest
frame in a one-slot buffer: when the pipeline is slower than the camera, old frames are
dropped, never queued, so the robot always acts on what the camera sees now. The control
thread ticks at a fixed rate (default 10 Hz); a tick without a new frame still runs the
safety layer, which is what lets the stale-frame watchdog stop the robot when the camera
dies.

It fails closed where the source says what it supplies (``guidenav.sources.SourceBase``): a
source without depth under ``safety.path.mode=depth`` is refused at start, and so is a loop
slower than the robot's own command timeout; each frame's capture stamp, odometry and depth
go to the safety layer (``SensorChecks``), which stops the robot when one of them fails. A
problem is said once, then at most every ``reminder_s`` while it keeps coming back.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import IO, Protocol

from guidenav.config import check_ranges, setting
from guidenav.control.safety import SafetyConfig, SensorChecks
from guidenav.control.speed_profile import SpeedProfileConfig, profiled_stop_s
from guidenav.errors import GuideNavError
from guidenav.repeat.event_stream import PROBLEMS, ProblemAnnouncements
from guidenav.repeat.pipeline import RepeatPipeline
from guidenav.repeat.rerun_log import RerunLogger
from guidenav.repeat.result import StepResult, TickStamp
from guidenav.repeat.telemetry import StageStats, TelemetryWriter, step_record
from guidenav.traveller.announcer import Announcer
from guidenav.traveller.commands import TravellerCommand, TravellerControl
from guidenav.types import Frame


@dataclass(frozen=True)
class LoopConfig:
    rate_hz: float = setting(10.0, ge=0.5, le=60)  # Hz: below 0.5 every tick is stale; 60 outruns the cameras
    # stop (gently) after this long; None: until the route ends
    max_seconds: float | None = setting(None, gt=0, le=86400)  # a day
    # longest time spent bringing the robot to rest before exiting
    wind_down_s: float = setting(3.0, ge=0, le=30)
    reminder_s: float = setting(10.0, ge=0, le=600)  # a problem that keeps coming back is said this often
    # the traveller's heartbeat (traveller.commands): the robot stands within this long of the last
    # beat; None: no deadman
    heartbeat_s: float | None = setting(None, gt=0, le=10)

    def __post_init__(self) -> None:
        check_ranges(self, "loop")


def deadman_trip_after_s(
    loop: LoopConfig, safety: SafetyConfig, profile: SpeedProfileConfig | None = None
) -> float | None:
    """How long after the last heartbeat the deadman trips (None: no heartbeat): early enough
    that the speed profile's stop from top speed (``profile``), noticed up to two ticks late,
    ends within ``heartbeat_s``."""
    if loop.heartbeat_s is None:
        return None
    profile = profile or SpeedProfileConfig()
    decel = min(profile.decel_max, safety.decel_v)
    stop_s = max(profiled_stop_s(safety.v_max, decel, profile.jerk), safety.w_max / safety.decel_w)
    return loop.heartbeat_s - stop_s - 2.0 / loop.rate_hz


@dataclass(frozen=True)
class SourceCapabilities:
    """What a frame source declared it supplies (``guidenav.sources.SourceBase``); an iterable
    that declares nothing supplies no odometry, stamps nothing trustworthy and may have depth."""

    provides_depth: bool | None
    provides_odometry: bool
    stamp_clock: str

    @staticmethod
    def of(frames: object) -> SourceCapabilities:
        return SourceCapabilities(
            getattr(frames, "provides_depth", None),
            bool(getattr(frames, "provides_odometry", False)),
            getattr(frames, "stamp_clock", "arrival"),
        )


def frame_age_s(frame: Frame, stamp_clock: str, arrived_at: float) -> float:
    """How long ago ``frame`` was captured (s, never negative): by its own stamp where the
    source's stamps are on this host's monotonic clock or on the epoch (``stamp_clock``), else
    since it arrived (``arrived_at``, monotonic)."""
    if stamp_clock == "monotonic" and math.isfinite(frame.timestamp):
        return max(0.0, time.monotonic() - frame.timestamp)
    if stamp_clock == "epoch" and math.isfinite(frame.timestamp):
        return max(0.0, time.time() - frame.timestamp)
    return max(0.0, time.monotonic() - arrived_at)


def require_depth(path_mode: str, provides_depth: bool | None) -> None:
    """Fail closed: the path-blocked stop in ``depth`` mode (the default) on a source known to
    supply no depth would check nothing, so the repeat is refused unless the user chose
    ``vision`` or ``off`` in so many words. ``provides_depth`` None: not known before frames
    arrive (each frame is checked then)."""
    if path_mode == "depth" and provides_depth is False:
        raise GuideNavError(
            "this source supplies no depth, and safety.path.mode=depth (the default) needs it for the "
            "path-blocked stop; use a depth camera (realsense:), or say --set safety.path.mode=vision "
            "(or =off) to repeat without depth"
        )


def check_start(cfg: LoopConfig, pipeline: RepeatPipeline, source: SourceCapabilities) -> None:
    """Refuse, in one line, what cannot be run safely, before anything moves."""
    driver = pipeline.driver
    if not (math.isfinite(cfg.rate_hz) and cfg.rate_hz > 0):
        raise GuideNavError(f"--rate must be a positive number, got {cfg.rate_hz}")
    period = 1.0 / cfg.rate_hz
    timeout = driver.command_timeout_s
    if timeout is not None and period >= timeout:
        raise GuideNavError(
            f"--rate {cfg.rate_hz:g} Hz sends a command every {period:g} s, but "
            f"{driver.robot_name} stops by itself {timeout:g} s after the last one; "
            f"use a rate above {1.0 / timeout:g} Hz"
        )
    stale = driver.safety.config.stale_after_s
    if period >= stale:
        raise GuideNavError(
            f"--rate {cfg.rate_hz:g} Hz ticks every {period:g} s, but a frame is stale after "
            f"safety.stale_after_s={stale:g} s; use a rate above {1.0 / stale:g} Hz"
        )
    check = pipeline.path_check
    require_depth(check.config.mode if check is not None else "off", source.provides_depth)
    trip = deadman_trip_after_s(cfg, driver.safety.config, driver.safety.profile)
    if cfg.heartbeat_s is not None and trip is not None and trip <= 0:
        raise GuideNavError(
            f"--heartbeat {cfg.heartbeat_s:g} s is too short: the stop from top speed, noticed up to "
            f"two ticks late, takes {cfg.heartbeat_s - trip:g} s"
        )


class LatestFrameSlot:
    """A one-slot buffer: ``put`` replaces whatever is there, ``take`` empties it."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._frame: Frame | None = None
        self.arrived_at = 0.0  # monotonic arrival of the frame in the slot
        self.received = 0
        self.dropped = 0  # frames replaced before anyone took them
        self.finished = False
        self.error: BaseException | None = None

    def put(self, frame: Frame) -> None:
        with self._lock:
            if self._frame is not None:
                self.dropped += 1
            self._frame = frame
            self.arrived_at = time.monotonic()
            self.received += 1

    def take(self) -> Frame | None:
        return self.take_with_arrival()[0]

    def take_with_arrival(self) -> tuple[Frame | None, float]:
        """The frame (None: none new) and when it arrived (monotonic)."""
        with self._lock:
            frame, self._frame = self._frame, None
            return frame, self.arrived_at

    def finish(self, error: BaseException | None = None) -> None:
        with self._lock:
            self.finished = True
            self.error = error


class CaptureThread(threading.Thread):
    """Feeds a frame source into a LatestFrameSlot until the source ends or ``halt`` is called."""

    def __init__(self, frames: Iterable[Frame], slot: LatestFrameSlot) -> None:
        super().__init__(name="guidenav-capture", daemon=True)
        self._frames = frames
        self.slot = slot
        self._halt = threading.Event()

    def halt(self) -> None:
        self._halt.set()

    def run(self) -> None:
        error = None
        try:
            for frame in self._frames:
                if self._halt.is_set():
                    break
                self.slot.put(frame)
        except BaseException as exc:  # handed to the control thread, which reports it
            error = exc
        finally:
            self.slot.finish(error)


@dataclass(frozen=True)
class LoopReport:
    ticks: int
    frames_processed: int
    frames_received: int
    frames_dropped: int
    seconds: float
    exit_reason: str
    stages: dict[str, dict[str, float]]

    @property
    def rate_hz(self) -> float:
        return self.ticks / self.seconds if self.seconds > 0 else 0.0


class RowSink(Protocol):
    """Takes each tick's telemetry row: the telemetry file, the ROS 2 state and event topics."""

    def write(self, record: dict) -> None: ...

    def close(self) -> None: ...


def _at_rest(result: StepResult) -> bool:
    return result.command.v == 0.0 and result.command.w == 0.0


class RepeatLoop:
    def __init__(
        self,
        pipeline: RepeatPipeline,
        frames: Iterable[Frame],
        announcer: Announcer,
        traveller: TravellerControl,
        config: LoopConfig | None = None,
        telemetry: TelemetryWriter | None = None,
        rerun: RerunLogger | None = None,
        clock: Callable[[], float] = time.monotonic,
        sinks: Sequence[RowSink] = (),
        out: IO[str] | None = None,
    ) -> None:
        self.pipeline = pipeline
        self.config = config or LoopConfig()
        self.announcer = announcer
        self.traveller = traveller
        self.telemetry = telemetry
        self.rerun = rerun
        self.sinks = (*([telemetry] if telemetry is not None else []), *sinks)  # each tick's row
        self.clock = clock
        self.out = out
        self.slot = LatestFrameSlot()
        self.capture = CaptureThread(frames, self.slot)
        self.stats = StageStats()
        self.ticks = 0
        self.processed = 0
        self.defective = 0  # frames that arrived damaged (undecodable, truncated)
        self.source = SourceCapabilities.of(frames)
        self.say = ProblemAnnouncements(announcer, self.config.reminder_s, time.monotonic)
        self._pending: list[str] = []  # the loop's own events, reported with the next tick

    def _event(self, event: str) -> None:
        """An event of the loop itself (started, paused, finished, ...): it goes to every sink
        with the next tick's number, as the pipeline's events of that tick do."""
        self._pending.append(event)

    def _traveller_commands(self) -> None:
        commands = self.traveller.poll()  # first: the beats that came since the last tick count
        self.traveller.check_deadman()  # the stop it makes is the safety layer's, said as ``deadman``
        while self.traveller.notices:
            self._event(self.traveller.notices.pop(0))
        for cmd in commands:
            if cmd == TravellerCommand.ESTOP:
                self.pipeline.driver.estop()
            elif cmd == TravellerCommand.RESET:
                self.pipeline.release_estop()
            elif cmd == TravellerCommand.GO:
                self.pipeline.go()
            elif cmd == TravellerCommand.START:
                self._event("started")
            elif cmd in (TravellerCommand.PAUSE, TravellerCommand.RESUME):
                self._event("paused" if cmd == TravellerCommand.PAUSE else "resumed")

    def _sensors(self, frame: Frame | None, now: float, arrived_at: float) -> SensorChecks:
        """What the safety layer must check of this frame, from what its source declared."""
        # tripped: held at the emergency deceleration (not the pause's gentle one) until resumed
        traveller = self.traveller
        deadman = traveller.deadman_tripped or (traveller.beats_missing() and not traveller.holding)
        if frame is None:
            return SensorChecks(deadman=deadman)
        check = self.pipeline.path_check
        needs_depth = check is not None and check.config.mode == "depth"
        needs_odometry = self.source.provides_odometry and self.pipeline.config.use_odometry
        return SensorChecks(
            captured_at=now - frame_age_s(frame, self.source.stamp_clock, arrived_at),
            odometry_fresh=(frame.odometry is not None) if needs_odometry else None,
            depth_present=(frame.depth is not None and frame.depth.ndim == 2) if needs_depth else None,
            deadman=deadman,
        )

    def _tick(self, hold: bool) -> StepResult:
        """One tick, numbered once here: its row, its rerun entry, its events and its DDS
        messages all carry this number and stamp."""
        now = self.clock()
        self.ticks += 1
        stamp = TickStamp(self.ticks, now, time.time())
        frame, arrived_at = self.slot.take_with_arrival()
        if frame is not None and frame.defect:
            # A damaged image is no image: the tick goes on without a fresh frame, and a run of
            # them trips the stale-frame watchdog ("Camera problem. Stopping.").
            self.defective += 1
            frame = None
        result = self.pipeline.step(frame, now, paused=hold, sensors=self._sensors(frame, now, arrived_at))
        if result.fresh:
            self.processed += 1
            self.stats.add(result.timings_ms)
        events = tuple(e for e in (*self._pending, *result.events) if self.say.admit(e))
        self._pending.clear()
        if self.sinks:
            record = step_record(stamp, result, frame, paused=hold, events=events)
            for sink in self.sinks:
                sink.write(record)
        if self.rerun is not None:
            self.rerun.log(stamp, frame.image if frame is not None else None, result, events)
        for event in events:
            self.announcer.announce(event)
        return result

    def _sleep_until(self, deadline: float) -> float:
        """Sleep to the next tick; a tick that ran late does not cause a burst of catch-up ticks."""
        period = 1.0 / self.config.rate_hz
        delay = deadline - self.clock()
        if delay > 0:
            time.sleep(delay)
            return deadline + period
        return self.clock() + period

    def _exit_reason(self, result: StepResult, started_at: float) -> str | None:
        if self.traveller.stop_requested:
            return "stopped by the traveller"
        if result.belief is not None and result.belief.goal_reached:
            return "arrived"
        if self.slot.finished and not result.fresh:
            return "source error" if self.slot.error is not None else "end of source"
        limit = self.config.max_seconds
        if limit is not None and self.clock() - started_at >= limit:
            return "time limit"
        return None

    def _wind_down(self, deadline_tick: float) -> float:
        """Keep ticking, holding, until the command is zero (bounded by ``wind_down_s``); the
        next tick's deadline."""
        until = self.clock() + self.config.wind_down_s
        while self.clock() < until:
            at_rest = _at_rest(self._tick(hold=True))
            deadline_tick = self._sleep_until(deadline_tick)
            if at_rest:
                break
        return deadline_tick

    def run(self) -> LoopReport:
        check_start(self.config, self.pipeline, self.source)
        driver = self.pipeline.driver
        started_at = self.clock()
        self.exit_reason = "interrupted"
        self._event("started" if self.traveller.started else "waiting_for_start")
        if not self.traveller.deadman_active:
            self._event("no_deadman")
        driver.safety.expect_ticks(1.0 / self.config.rate_hz)
        self.capture.start()
        driver.start_watchdog(self.clock, estop_requested=self.traveller.estop_requested)
        try:
            deadline = started_at + 1.0 / self.config.rate_hz
            while True:
                self._traveller_commands()
                result = self._tick(hold=self.traveller.holding)
                exit_reason = self._exit_reason(result, started_at)
                if exit_reason is not None:
                    self.exit_reason = exit_reason
                    break
                deadline = self._sleep_until(deadline)
            self._wind_down(deadline)
            self._event("finished")
            self._tick(hold=True)  # the last tick (at its time): it carries "finished" to every sink
        except KeyboardInterrupt:
            raise
        except BaseException:
            self.exit_reason = "stopped by an error"  # the error itself is the CLI's one line
            raise
        finally:
            # Runs on every exit, Ctrl-C and SIGTERM included: the robot is told to stop first.
            self.capture.halt()
            self.pipeline.driver.close()
            report = LoopReport(
                self.ticks,
                self.processed,
                self.slot.received,
                self.slot.dropped,
                self.clock() - started_at,
                self.exit_reason,
                self.stats.summary(),
            )
            self._print_report(report)
            self.capture.join(timeout=1.0)
        if self.slot.error is not None:
            error = self.slot.error
            if isinstance(error, GuideNavError):
                raise error
            raise GuideNavError(f"the frame source failed: {type(error).__name__}: {error}") from error
        return report

    def _print_report(self, report: LoopReport) -> None:
        out = self.out or sys.stderr
        print(
            f"repeat: {report.exit_reason}; {report.ticks} ticks in {report.seconds:.1f} s "
            f"({report.rate_hz:.2f} Hz), {report.frames_processed} frames processed, "
            f"{report.frames_dropped} dropped"
            + (f", {self.defective} damaged" if self.defective else ""),
            file=out,
        )
        if report.frames_processed:
            print(self.stats.table(), file=out, flush=True)


__all__ = [
    "PROBLEMS",
    "CaptureThread",
    "LatestFrameSlot",
    "LoopConfig",
    "LoopReport",
    "ProblemAnnouncements",
    "RepeatLoop",
    "SourceCapabilities",
    "check_start",
    "deadman_trip_after_s",
    "frame_age_s",
]
