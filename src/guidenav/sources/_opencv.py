"""OpenCV's VideoCapture, quiet: shared by ``video:`` and ``cam:``."""

from __future__ import annotations

from contextlib import contextmanager

import cv2

_OPENCV_LOG_SILENT = 0


@contextmanager
def opencv_quiet():
    """Mute OpenCV's own console warnings while probing a device: our SourceError says it in one line."""
    previous = cv2.getLogLevel()
    cv2.setLogLevel(_OPENCV_LOG_SILENT)
    try:
        yield
    finally:
        cv2.setLogLevel(previous)
