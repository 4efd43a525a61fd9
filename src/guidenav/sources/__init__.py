"""Where frames come from: one spec string picks the source everywhere.

``open_source("folder:PATH")``, ``"video:PATH"``, ``"cam:0"``, ``"realsense:"``,
``"bag:PATH#/topic"``, ``"ros2:/topic"``, ``"go2:..."``. Every source is an
iterable of :class:`~guidenav.types.Frame` (RGB uint8), a context manager, and exposes
``intrinsics`` (or None) and ``frame_count`` (or None for live streams), so teach, repeat and
the evaluations never care whether frames come from a robot or from a recording.
"""

from __future__ import annotations

import importlib
import math
import time
from collections.abc import Iterator, Sequence
from typing import Any, Protocol, runtime_checkable

from guidenav.errors import SourceError
from guidenav.types import CameraIntrinsics, Frame


@runtime_checkable
class FrameSource(Protocol):
    """An iterable of Frames that owns a device or file and releases it on close."""

    intrinsics: CameraIntrinsics | None
    frame_count: int | None

    def __iter__(self) -> Iterator[Frame]: ...

    def close(self) -> None: ...

    def __enter__(self) -> FrameSource: ...

    def __exit__(self, *exc: object) -> None: ...


class SourceBase:
    """Context-manager plumbing shared by the sources of this package."""

    intrinsics: CameraIntrinsics | None = None
    frame_count: int | None = None
    live: bool = False  # a camera or topic with no end of its own: Ctrl-C is how a teach from it ends

    def close(self) -> None:
        """Release the device or file; the default has nothing to release."""

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class FrameListSource(SourceBase):
    """Frames already in memory (benchmarks, simulator hand-offs, tests); nothing to decode."""

    def __init__(self, frames: Sequence[Frame], intrinsics: CameraIntrinsics | None = None) -> None:
        self._frames = list(frames)
        self.intrinsics = intrinsics
        self.frame_count = len(self._frames)

    def __iter__(self) -> Iterator[Frame]:
        return iter(self._frames)


def paced(frames: Iterator[Frame]) -> Iterator[Frame]:
    """Yield recorded frames no faster than their timestamps say, like a live camera."""
    start_wall = start_stamp = None
    for frame in frames:
        if start_wall is None:
            start_wall, start_stamp = time.monotonic(), frame.timestamp
        else:
            delay = (frame.timestamp - start_stamp) - (time.monotonic() - start_wall)
            if delay > 0:
                time.sleep(delay)
        yield frame


# Schemes served by modules other stages own; imported only when asked for, so a missing
# optional dependency (DDS, the Unitree SDK) never breaks the offline sources.
_EXTERNAL_SCHEMES = {
    "ros2": ("guidenav.sources.ros2", "open_ros2_source"),
    "go2": ("guidenav.sources.go2", "open_go2_source"),
}

SCHEMES = ("folder", "video", "cam", "realsense", "bag", *_EXTERNAL_SCHEMES)


def open_source(
    spec: str,
    *,
    fps: float | None = None,
    odom_topic: str | None = None,
    realtime: bool = False,
    **kwargs: Any,
) -> FrameSource:
    """Open the source named by ``spec`` (``scheme:rest``); bad specs raise SourceError.

    ``fps`` sets timestamps for sources without their own clock (folders) or overrides a
    video's; ``odom_topic`` names the odometry topic of a bag; ``realtime`` replays a
    recording at its own pace, as a live camera would deliver it. ``kwargs`` are settings of
    the sources other modules serve (``ros2:``, ``go2:``); the built-in ones take none.
    """
    scheme, sep, rest = spec.partition(":")
    if not sep or scheme not in SCHEMES:
        raise SourceError(
            f"source {spec!r} is not of the form SCHEME:..., with SCHEME one of {', '.join(SCHEMES)}"
        )
    if kwargs and scheme not in _EXTERNAL_SCHEMES:
        raise SourceError(f"source '{scheme}:' takes no settings ({', '.join(sorted(kwargs))})")
    if fps is not None and not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
        raise SourceError(f"--fps must be a positive number, got {fps}")
    if scheme == "folder":
        from guidenav.sources.folder import FolderSource

        return FolderSource(rest, fps=fps, realtime=realtime)
    if scheme == "video":
        from guidenav.sources.opencv import VideoFileSource

        return VideoFileSource(rest, fps=fps, realtime=realtime)
    if scheme == "cam":
        from guidenav.sources.opencv import CameraSource

        return CameraSource(rest, fps=fps)
    if scheme == "realsense":
        from guidenav.sources.realsense import RealSenseSource

        return RealSenseSource(rest, fps=fps)
    if scheme == "bag":
        from guidenav.sources.bag import BagSource

        return BagSource(rest, odom_topic=odom_topic, realtime=realtime)
    module_name, func_name = _EXTERNAL_SCHEMES[scheme]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        raise SourceError(
            f"source scheme '{scheme}:' is not available in this installation ({exc.name} is missing)"
        ) from exc
    return getattr(module, func_name)(rest, fps=fps, odom_topic=odom_topic, **kwargs)


__all__ = ["FrameSource", "FrameListSource", "SCHEMES", "SourceBase", "open_source", "paced"]
