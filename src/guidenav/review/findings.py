"""What a trainer should look at in a taught route: per-keyframe quality figures and flags.

Teach's quality gate refuses frames that are unusable on their own (black, saturated, far too
blurred for any scene). What gets past it can still be weak *for this route*: a frame blurred
by a jolt is sharp enough to pass an absolute threshold in a textured street, yet much softer
than its neighbours, and a robot that stood still leaves near-identical keyframes behind. So
the review measures each stored image again and flags it against two references:

- the gate itself, with today's settings (a map taught with other settings may hold frames
  the gate now refuses);
- the route itself: sharpness well below that of the keyframe's neighbours ("blurred"), or an
  image change from the previous keyframe well below the route's typical change
  ("almost the same as the one before"). Relative measures keep one default valid for a textured street and a
  bare corridor alike, and comparing with the neighbours, not the whole route, leaves alone a
  stretch that is soft for a reason (a blank wall seen for several metres), which no trainer
  could fix by dropping keyframes. On KITTI's street excerpts and the simulator's demo route
  no frame falls under 0.73 of its neighbours' median, and 9 px of motion blur brings the
  median frame to 0.22-0.37 (``experiments/review_flags.py``). The flag sits at 0.6: a flag is
  only a suggestion to look, so it leans towards catching blur (all of KITTI's blurred frames,
  98 % of the simulator's, whose flat-shaded walls keep more of their sharpness).

Exposure is judged the same two ways: a share of clipped pixels well under the gate's limit
(a frame half black or white matches poorly long before the gate refuses it), or a mean grey
level far from the neighbours'. A darkened frame also loses Laplacian energy (it scales with
the square of the contrast), so a frame that is too dark or too bright is not called blurred
as well: its softness is the exposure's, and the exposure is what the trainer should hear.

The page speaks a trainer's words ("sharp / softer than its neighbours / blurred", "too dark /
too bright", "almost the same as the one before"); the figures behind them stay in ``reasons``
and the figures table, one click away.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from guidenav.config import check_ranges, setting
from guidenav.mapping.topomap import TopoMap
from guidenav.teach.quality import FrameQuality, QualityConfig, assess

_CHANGE_SIZE = (32, 24)  # the image change is measured on grey thumbnails this small
SAME_AS_BEFORE = "almost the same as the one before"


@dataclass(frozen=True)
class ReviewConfig:
    # sharpness below this share of the median of its neighbours' is flagged "blurred"
    # (experiments/review_flags.py measures both sides of it)
    relative_sharpness: float = setting(0.6, gt=0, lt=1)
    # below this share (and above relative_sharpness) a keyframe is called "softer than its
    # neighbours" on the page, without a flag: KITTI's frames keep 0.73 and more
    softer_sharpness: float = setting(0.85, gt=0, lt=1)
    # a mean grey level below this share of its neighbours' median is "too dark"; the same share
    # of their headroom to white (255 - grey) is "too bright"
    relative_exposure: float = setting(0.6, gt=0, lt=1)
    neighbours: int = setting(4, ge=1, le=100)  # keyframes on each side that the sharpness is compared with
    # an image change from the previous keyframe below this share of the route's median change
    # is flagged "almost the same as the one before"
    relative_change: float = setting(0.15, gt=0, lt=1)
    # share of pixels crushed to black or clipped to white that is flagged "too dark" or "too bright"
    clipped_fraction: float = setting(0.3, gt=0, le=1)
    quality: QualityConfig = field(default_factory=QualityConfig)  # the teach gate's settings

    def __post_init__(self) -> None:
        check_ranges(self, "review")


@dataclass(frozen=True)
class KeyframeFindings:
    index: int
    score: float  # the quality score stored at teach time, in [0, 1]
    sharpness: float  # variance of the Laplacian, as the gate measures it
    neighbour_sharpness: float  # the median of the neighbours' (nan for a route of one keyframe)
    mean_intensity: float
    neighbour_intensity: float  # the median of the neighbours' mean grey level (nan when alone)
    clipped_fraction: float
    change: float  # mean absolute grey change from the previous keyframe (nan for the first)
    change_ratio: float  # change / the route's median change (nan for the first)
    flags: tuple[str, ...]  # FLAGS' words, and "gate: <reason>"
    reasons: tuple[str, ...]  # one sentence per flag, with its figures
    words: tuple[str, ...]  # how the keyframe looks, in a trainer's words (flagged or not)

    @property
    def flagged(self) -> bool:
        return bool(self.flags)

    @property
    def sharpness_ratio(self) -> float:
        """Sharpness as a share of the neighbours' median (nan for a route of one keyframe)."""
        return self.sharpness / self.neighbour_sharpness if self.neighbour_sharpness > 0 else math.nan


@dataclass(frozen=True)
class RouteFindings:
    keyframes: tuple[KeyframeFindings, ...]
    median_change: float  # grey levels from one keyframe to the next, the route's median

    @property
    def suggestions(self) -> list[KeyframeFindings]:
        """The keyframes worth a look, in route order."""
        return [k for k in self.keyframes if k.flagged]


def _grey(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image


def neighbour_medians(values: list[float], span: int) -> list[float]:
    """For each value, the median of up to ``span`` values on each side of it (itself left out)."""
    if len(values) < 2:
        return [math.nan] * len(values)
    sides = [values[max(0, i - span) : i] + values[i + 1 : i + 1 + span] for i in range(len(values))]
    return [float(np.median(side)) for side in sides]


def _exposure(quality: FrameQuality, local_mean: float, config: ReviewConfig) -> tuple[str, str] | None:
    """("too dark" or "too bright", its sentence with the figures), or None when well exposed."""
    mean, clipped = quality.mean_intensity, quality.clipped_fraction
    if clipped > config.clipped_fraction:
        word = "too dark" if mean < 128 else "too bright"
        return word, f"{word}: {clipped:.0%} of pixels are black or clipped (grey level {mean:.0f})"
    if not math.isfinite(local_mean):
        return None
    if mean < config.relative_exposure * local_mean:
        return "too dark", f"too dark: grey level {mean:.0f}, its neighbours' {local_mean:.0f}"
    if 255 - mean < config.relative_exposure * (255 - local_mean):
        return "too bright", f"too bright: grey level {mean:.0f}, its neighbours' {local_mean:.0f}"
    return None


@dataclass(frozen=True)
class KeyframeMeasures:
    """What one keyframe image measures on its own (``measure``): the costly part of the review,
    a decode and two passes over the image. It depends on the image alone, so the review server
    keeps it by the image's content and an edit elsewhere in the route measures nothing again."""

    quality: FrameQuality  # as the teach gate, with today's settings, measures it
    small_grey: np.ndarray  # the grey thumbnail (uint8, _CHANGE_SIZE) image changes are measured on


def measure(image: np.ndarray, config: ReviewConfig | None = None) -> KeyframeMeasures:
    config = config or ReviewConfig()
    small = cv2.resize(_grey(image), _CHANGE_SIZE, interpolation=cv2.INTER_AREA)
    return KeyframeMeasures(assess(image, config.quality), small)


def image_changes(measured: list[KeyframeMeasures]) -> list[float]:
    """The mean absolute grey change from the previous keyframe (nan for the first)."""
    small = [m.small_grey.astype(np.float32) for m in measured]
    return [math.nan] + [float(np.mean(np.abs(b - a))) for a, b in zip(small[:-1], small[1:], strict=True)]


def median_change(measured: list[KeyframeMeasures]) -> float:
    """The route's median image change from one keyframe to the next (nan below 2 keyframes)."""
    return float(np.nanmedian(image_changes(measured))) if len(measured) > 1 else math.nan


def review_route(topo: TopoMap, config: ReviewConfig | None = None) -> RouteFindings:
    """Measure every keyframe of ``topo`` and flag the ones a trainer should look at."""
    config = config or ReviewConfig()
    measured = [measure(kf.image, config) for kf in topo.keyframes]
    indices = [kf.index for kf in topo.keyframes]
    return judge(measured, indices, [float(kf.quality) for kf in topo.keyframes], config)


def judge(
    measured: list[KeyframeMeasures],
    indices: list[int],
    scores: list[float],
    config: ReviewConfig | None = None,
    route_median_change: float | None = None,
) -> RouteFindings:
    """Flag the keyframes ``indices`` (a route in order, or a stretch of one) from their measures,
    each against its neighbours and the route's median change: cheap, so it is redone whole
    after every edit. ``route_median_change``: that of the whole route when ``measured`` is
    only a stretch of it (nan where it is not known yet: nothing is then called the same as the
    one before); None: the median of ``measured``."""
    config = config or ReviewConfig()
    changes = image_changes(measured)
    median = median_change(measured) if route_median_change is None else route_median_change
    quality = [m.quality for m in measured]
    around = neighbour_medians([q.sharpness for q in quality], config.neighbours)
    around_mean = neighbour_medians([q.mean_intensity for q in quality], config.neighbours)
    found = [
        _judge_one(
            index, score, q, change, change / median if median > 0 else math.nan, local, local_mean, config
        )
        for index, score, q, change, local, local_mean in zip(
            indices, scores, quality, changes, around, around_mean, strict=True
        )
    ]
    return RouteFindings(tuple(found), median)


def _judge_one(
    index: int,
    score: float,
    quality: FrameQuality,
    change: float,
    change_ratio: float,
    local: float,
    local_mean: float,
    config: ReviewConfig,
) -> KeyframeFindings:
    flags, reasons, words = [], [], []
    if not quality.passed:
        flags.append(f"gate: {quality.reason}")
        reasons.append(f"the quality gate would refuse it today ({quality.reason})")
    exposure = _exposure(quality, local_mean, config)
    ratio = quality.sharpness / local if local > 0 else math.nan
    if exposure is None and ratio < config.relative_sharpness:
        flags.append("blurred")
        reasons.append(
            f"blurred: sharpness {quality.sharpness:.0f} is {ratio:.2f}x that of its neighbours ({local:.0f})"
        )
        words.append("blurred")
    elif exposure is None:
        words.append("softer than its neighbours" if ratio < config.softer_sharpness else "sharp")
    if exposure is not None:
        flags.append(exposure[0])
        reasons.append(exposure[1])
    words.append(exposure[0] if exposure else "well exposed")
    if change_ratio < config.relative_change:
        flags.append(SAME_AS_BEFORE)
        reasons.append(
            f"{SAME_AS_BEFORE} (keyframe {index - 1}): it changed {change:.1f} grey levels, "
            f"{change_ratio:.2f}x the route's median step"
        )
        words.append(SAME_AS_BEFORE)
    return KeyframeFindings(
        index=index,
        score=score,
        sharpness=quality.sharpness,
        neighbour_sharpness=local,
        mean_intensity=quality.mean_intensity,
        neighbour_intensity=local_mean,
        clipped_fraction=quality.clipped_fraction,
        change=change,
        change_ratio=change_ratio,
        flags=tuple(flags),
        reasons=tuple(reasons),
        words=tuple(words),
    )
