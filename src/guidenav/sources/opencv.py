"""``video:PATH`` and ``cam:N`` through OpenCV's VideoCapture.

A video's timestamps come from the container (or ``index / --fps`` when given); a camera's
from the monotonic clock at capture, because that is what repeat's watchdog compares against.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2

from guidenav.errors import SourceError
from guidenav.sources import SourceBase, paced
from guidenav.types import Frame

_OPENCV_LOG_SILENT = 0


@contextmanager
def _opencv_quiet():
    """Mute OpenCV's own console warnings while probing a device: our SourceError says it in one line."""
    previous = cv2.getLogLevel()
    cv2.setLogLevel(_OPENCV_LOG_SILENT)
    try:
        yield
    finally:
        cv2.setLogLevel(previous)


class VideoFileSource(SourceBase):
    def __init__(self, path: str, fps: float | None = None, realtime: bool = False) -> None:
        self.path = Path(path).expanduser()
        if not self.path.is_file():
            raise SourceError(f"video file not found: {self.path}")
        with _opencv_quiet():
            self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            raise SourceError(f"OpenCV cannot open video {self.path} (unsupported codec or not a video)")
        if fps is not None and fps <= 0:
            raise SourceError(f"--fps must be positive, got {fps}")
        self.fps = fps
        self.realtime = realtime
        count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self.frame_count = count if count > 0 else None
        self.intrinsics = None

    def _frames(self) -> Iterator[Frame]:
        container_fps = self._cap.get(cv2.CAP_PROP_FPS) or 0.0
        index = 0
        while True:
            ok, bgr = self._cap.read()
            if not ok:
                return
            if self.fps is not None:
                stamp = index / self.fps
            elif container_fps > 0:
                stamp = index / container_fps
            else:
                stamp = self._cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
            yield Frame(image=cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), timestamp=stamp, index=index)
            index += 1

    def __iter__(self) -> Iterator[Frame]:
        return paced(self._frames()) if self.realtime else self._frames()

    def close(self) -> None:
        self._cap.release()


class CameraSource(SourceBase):
    live = True

    def __init__(self, device: str, fps: float | None = None) -> None:
        if not device.strip().isdigit():
            raise SourceError(f"cam: expects a camera number such as cam:0, got cam:{device}")
        self.device = int(device)
        with _opencv_quiet():
            self._cap = cv2.VideoCapture(self.device)
        if not self._cap.isOpened():
            raise SourceError(
                f"camera {self.device} cannot be opened (not connected, or in use by another program)"
            )
        if fps is not None:
            self._cap.set(cv2.CAP_PROP_FPS, float(fps))
        self.frame_count = None
        self.intrinsics = None

    def __iter__(self) -> Iterator[Frame]:
        index = 0
        while True:
            ok, bgr = self._cap.read()
            if not ok:
                raise SourceError(f"camera {self.device} stopped delivering frames")
            yield Frame(image=cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), timestamp=time.monotonic(), index=index)
            index += 1

    def close(self) -> None:
        self._cap.release()
