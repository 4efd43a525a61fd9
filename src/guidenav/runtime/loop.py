"""The live repeat loop: a capture thread, a fixed control rate, telemetry and announcements.

The capture thread reads the frame source as fast as it delivers and keeps only the newest
frame in a one-slot buffer: when the pipeline is slower than the camera, old frames are
dropped, never queued, so the robot always acts on what the camera sees now. The control
thread ticks at a fixed rate (default 10 Hz); a tick without a new frame still runs the
safety layer, which is what lets the stale-frame watchdog stop the robot when the camera
dies.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import IO, Protocol

from guidenav.config import check_ranges, setting
from guidenav.errors import GuideNavError
from guidenav.runtime.announcer import Announcer
from guidenav.runtime.pipeline import RepeatPipeline, StepResult
from guidenav.runtime.rerun_log import RerunLogger
from guidenav.runtime.telemetry import StageStats, TelemetryWriter, step_record
from guidenav.runtime.traveller import TravellerCommand, TravellerControl
from guidenav.types import Frame


@dataclass(frozen=True)
class LoopConfig:
    rate_hz: float = setting(10.0, gt=0)
    # stop (gently) after this long; None: until the route ends
    max_seconds: float | None = setting(None, gt=0)
    wind_down_s: float = setting(3.0, ge=0)  # longest time spent bringing the robot to rest before exiting

    def __post_init__(self) -> None:
        check_ranges(self, "loop")


class LatestFrameSlot:
    """A one-slot buffer: ``put`` replaces whatever is there, ``take`` empties it."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._frame: Frame | None = None
        self.received = 0
        self.dropped = 0  # frames replaced before anyone took them
        self.finished = False
        self.error: BaseException | None = None

    def put(self, frame: Frame) -> None:
        with self._lock:
            if self._frame is not None:
                self.dropped += 1
            self._frame = frame
            self.received += 1

    def take(self) -> Frame | None:
        with self._lock:
            frame, self._frame = self._frame, None
            return frame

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
    """Takes each tick's telemetry row: the telemetry file, the ROS 2 state topic."""

    def write(self, record: dict) -> None: ...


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
        state: RowSink | None = None,
        out: IO[str] | None = None,
    ) -> None:
        self.pipeline = pipeline
        self.config = config or LoopConfig()
        self.announcer = announcer
        self.traveller = traveller
        self.telemetry = telemetry
        self.rerun = rerun
        self.state = state
        self.clock = clock
        self.out = out
        self.slot = LatestFrameSlot()
        self.capture = CaptureThread(frames, self.slot)
        self.stats = StageStats()
        self.ticks = 0
        self.processed = 0
        self.defective = 0  # frames that arrived damaged (undecodable, truncated)

    def _traveller_commands(self) -> None:
        for cmd in self.traveller.poll():
            if cmd == TravellerCommand.ESTOP:
                self.pipeline.driver.estop()
            elif cmd == TravellerCommand.RESET:
                self.pipeline.release_estop()
            elif cmd == TravellerCommand.GO:
                self.pipeline.go()
            elif cmd == TravellerCommand.START:
                self.announcer.announce("started")
            elif cmd in (TravellerCommand.PAUSE, TravellerCommand.RESUME):
                self.announcer.announce("paused" if cmd == TravellerCommand.PAUSE else "resumed")

    def _tick(self, hold: bool) -> StepResult:
        now = self.clock()
        frame = self.slot.take()
        if frame is not None and frame.defect:
            # A damaged image is no image: the tick goes on without a fresh frame, and a run of
            # them trips the stale-frame watchdog ("Camera problem. Stopping.").
            self.defective += 1
            frame = None
        result = self.pipeline.step(frame, now, paused=hold)
        self.ticks += 1
        if result.fresh:
            self.processed += 1
            self.stats.add(result.timings_ms)
        if self.telemetry is not None or self.state is not None:
            record = step_record(self.ticks, now, result, frame, paused=hold)
            for sink in (self.telemetry, self.state):
                if sink is not None:
                    sink.write(record)
        if self.rerun is not None:
            self.rerun.log(frame.image if frame is not None else None, result)
        for event in result.events:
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

    def _wind_down(self, deadline_tick: float) -> None:
        """Keep ticking, holding, until the command is zero (bounded by ``wind_down_s``)."""
        until = self.clock() + self.config.wind_down_s
        while self.clock() < until:
            if _at_rest(self._tick(hold=True)):
                return
            deadline_tick = self._sleep_until(deadline_tick)

    def run(self) -> LoopReport:
        if not (math.isfinite(self.config.rate_hz) and self.config.rate_hz > 0):
            raise GuideNavError(f"--rate must be a positive number, got {self.config.rate_hz}")
        started_at = self.clock()
        self.exit_reason = "interrupted"
        if self.traveller.started:
            self.announcer.announce("started")
        self.capture.start()
        self.pipeline.driver.start_watchdog(self.clock)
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
            self.announcer.announce("finished")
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


__all__ = ["CaptureThread", "LatestFrameSlot", "LoopConfig", "LoopReport", "RepeatLoop"]
