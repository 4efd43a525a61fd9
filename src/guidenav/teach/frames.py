"""The teach's frame loop: each frame through the quality gate, the descriptor and the selector.

Why a module of its own: this is the part that runs once per frame, and its state (distance
travelled, counters, the last usable frame, the route's frame size) is the ``RouteBuilder``'s
alone. Frames are described in batches (one ``describe`` call per ``batch_size`` frames, which
is what makes learned descriptors fast), but selection stays strictly sequential so that the
result does not depend on the batch size. Each keyframe is committed to the map file as soon as
it is chosen, so an interrupted teach still holds every keyframe chosen so far. The route's
frame size is the one its first usable frames agree on; a frame that is damaged or of another
size is skipped and counted.
"""

from __future__ import annotations

import math
import sys
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from guidenav.errors import GuideNavError, SourceError
from guidenav.sources import FrameSource
from guidenav.teach.marks import MarkSource, RecentFrames, TeachMark
from guidenav.teach.quality import FrameQuality, assess
from guidenav.teach.selection import Candidate
from guidenav.types import Frame, Keyframe, Pose2D


@dataclass
class PendingFrame:
    """A quality-passed frame with its descriptor, waiting for the selector's verdict."""

    frame: Frame
    descriptor: np.ndarray
    quality: FrameQuality
    distance_m: float


def _check_image(frame: Frame) -> None:
    image = frame.image
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        shape = getattr(image, "shape", None)
        raise SourceError(f"frame {frame.index}: expected an RGB uint8 (H, W, 3) image, got {shape}")


class RouteBuilder:
    """The running state of one teach: distance travelled, counters, and the last usable frame."""

    def __init__(
        self, descriptor, selector, store, route, config, recorder, strict: bool = False, marks=()
    ) -> None:
        self.descriptor, self.selector, self.store, self.route = descriptor, selector, store, route
        self.config, self.recorder = config, recorder
        self.kept: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.frames = self.keyframes = 0
        self.distance_m = 0.0
        self.prev_odometry: Pose2D | None = None
        self.last_good: PendingFrame | None = None
        self.last_kept_index = -1
        self.size: tuple[int, int] | None = None  # (width, height) of the route: its first frame's
        self.skipped: Counter[str] = Counter()
        self.first_skipped = ""
        self.strict = strict  # the first unusable frame is fatal
        self.mark_sources: Sequence[MarkSource] = marks
        self.marks: list[TeachMark] = []  # as the trainer marked them, back-dated by the reaction time
        self.recent = RecentFrames(keep_s=2.0 * config.mark_reaction_s + 1.0)
        self.kept_frames: list[tuple[int, int, float]] = []  # keyframe index, source frame, distance

    def add(self, pending: PendingFrame, reason: str) -> None:
        f = pending.frame
        keyframe = Keyframe(
            index=self.keyframes,
            image=f.image,
            descriptor=pending.descriptor,
            timestamp=f.timestamp,
            distance_m=pending.distance_m,
            quality=pending.quality.score,
            odometry=f.odometry,
            source_index=f.index,
        )
        self.store.add_keyframe(self.route, keyframe, self.config.keyframe_images)
        self.kept_frames.append((self.keyframes, f.index, pending.distance_m))
        self.keyframes += 1
        self.last_kept_index = f.index
        self.kept[reason] += 1

    def _unusable(self, frame: Frame) -> str:
        """Why ``frame`` cannot become part of the route ("" when it can)."""
        if frame.defect:
            return frame.defect
        _check_image(frame)
        height, width = frame.image.shape[:2]
        if self.size is None:
            self.size = (width, height)
        elif (width, height) != self.size:
            route_w, route_h = self.size
            return f"frame {frame.index} is {width}x{height}, the route's frames are {route_w}x{route_h}"
        return ""

    def _skip(self, frame: Frame, why: str) -> None:
        """Leave an unusable frame out and count it; ``strict`` teaches stop at the first."""
        if self.strict:
            raise SourceError(f"{why} (teach --strict stops at the first unusable frame)")
        kind = "wrong size" if frame.defect == "" else "unreadable"
        if not self.skipped:
            self.first_skipped = why
            tqdm.write(f"teach: warning: skipping {why}; later unusable frames are counted", file=sys.stderr)
        self.skipped[kind] += 1

    def _gate(self, frame: Frame) -> tuple[FrameQuality, float] | None:
        """Record the frame, advance the odometry distance, and judge its quality (None: unusable)."""
        self.frames += 1
        why = self._unusable(frame)
        if why:
            self._skip(frame, why)
            return None
        if self.recorder:
            self.recorder.write(frame)
        odom = frame.odometry
        if odom is not None:
            if self.prev_odometry is not None:
                self.distance_m += math.hypot(odom.x - self.prev_odometry.x, odom.y - self.prev_odometry.y)
            self.prev_odometry = odom
        self.recent.add(frame.timestamp, frame.index, self.distance_m)
        reaction_s = self.config.mark_reaction_s
        for source in self.mark_sources:  # the trainer's marks: where the robot was a reaction time ago
            self.marks += [self.recent.mark(kind, frame.timestamp, reaction_s) for kind in source.poll()]
        return assess(frame.image, self.config.quality), self.distance_m

    def process(self, batch: list[Frame]) -> None:
        """One descriptor call for the batch's usable frames, then selection frame by frame."""
        passed: list[tuple[Frame, FrameQuality, float]] = []
        for frame in batch:
            judged = self._gate(frame)
            if judged is None:
                continue
            quality, distance = judged
            if quality.passed:
                passed.append((frame, quality, distance))
            else:
                self.rejected[quality.reason] += 1
        if not passed:
            return
        vectors = self.descriptor.describe([f.image for f, _, _ in passed])
        if vectors.shape != (len(passed), self.descriptor.dim) or not np.all(np.isfinite(vectors)):
            raise GuideNavError(
                f"descriptor {self.descriptor.name} returned bad vectors of shape {vectors.shape}"
            )
        for (frame, quality, distance), vector in zip(passed, vectors, strict=True):
            pending = PendingFrame(frame, vector, quality, distance)
            reason = self.selector.consider(Candidate(frame.index, frame.timestamp, vector, frame.odometry))
            if reason:
                self.add(pending, reason)
            self.last_good = pending

    def keep_destination(self) -> None:
        if self.last_good is not None and self.last_good.frame.index != self.last_kept_index:
            self.add(self.last_good, "last")


# The route's frame size is the first size this many consecutive usable frames share, or, when
# none agree that soon, the commonest among the first SIZE_LOOKAHEAD_FRAMES.
SIZE_AGREEMENT_FRAMES = 3
SIZE_LOOKAHEAD_FRAMES = 30


def _usable_size(frame: Frame) -> tuple[int, int] | None:
    """(width, height) of a frame that could join a route; None for a defective or malformed one."""
    image = frame.image
    if frame.defect or not isinstance(image, np.ndarray) or image.ndim != 3:
        return None
    return image.shape[1], image.shape[0]


def _settle_size(frames: Iterator[Frame], run: RouteBuilder) -> Iterator[Frame]:
    """``frames`` unchanged and in order, with ``run.size`` settled before the first is judged.

    The size is agreed on by the first few usable frames rather than taken from the first one:
    one odd first frame (a stray image in a folder, a camera that starts at another resolution)
    is then skipped as the wrong size, instead of making every later frame the wrong size and
    leaving a one-keyframe route. A source of one size settles at its third frame."""
    buffered: list[Frame] = []
    streak: list[tuple[int, int]] = []
    for frame in frames:
        buffered.append(frame)
        size = _usable_size(frame)
        if size is not None:
            streak = [*streak, size] if streak and streak[-1] == size else [size]
        if len(streak) >= SIZE_AGREEMENT_FRAMES or len(buffered) >= SIZE_LOOKAHEAD_FRAMES:
            break
    sizes = Counter(size for size in map(_usable_size, buffered) if size is not None)
    if len(streak) >= SIZE_AGREEMENT_FRAMES:
        run.size = streak[0]
    elif sizes:  # ties go to the size seen first
        run.size = sizes.most_common(1)[0][0]
    yield from buffered
    yield from frames


def read_frames(source: FrameSource, run: RouteBuilder, bar: tqdm, batch_size: int) -> bool:
    """Feed the source to ``run`` in batches; True when Ctrl-C ended a live source's teach."""
    batch: list[Frame] = []
    processing = False
    try:
        for frame in _settle_size(iter(source), run):
            batch.append(frame)
            if len(batch) == batch_size:
                processing = True
                run.process(batch)
                processing = False
                bar.update(len(batch))
                bar.set_postfix(keyframes=run.keyframes)
                batch = []
    except KeyboardInterrupt:
        if not getattr(source, "live", False):
            raise  # a recording has its own end: Ctrl-C there means stop, not "done"
        if not processing:  # interrupted mid-batch, some of it is in already: the rest is dropped
            run.process(batch)
        return True
    run.process(batch)
    bar.update(len(batch))
    return False
