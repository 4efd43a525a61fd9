"""``realsense:[SERIAL]`` — the colour stream of an Intel RealSense (optional ``pyrealsense2``).

Only colour is used: GuideNav is vision-only by design, the depth stream is never opened.
Intrinsics come from the device's factory calibration.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Iterator

import numpy as np

from guidenav.errors import SourceError
from guidenav.registry import NoSettings
from guidenav.sources import SOURCES, SourceBase, SourceOptions
from guidenav.types import CameraIntrinsics, Frame

COLOR_WIDTH, COLOR_HEIGHT, DEFAULT_FPS = 640, 480, 30


def _import_pyrealsense2():
    try:
        return importlib.import_module("pyrealsense2")
    except ImportError as exc:
        raise SourceError(
            "realsense: needs the optional package pyrealsense2 (pip install 'guidenav[realsense]')"
        ) from exc


class RealSenseSource(SourceBase):
    live = True

    def __init__(self, serial: str = "", fps: float | None = None) -> None:
        rs = _import_pyrealsense2()
        devices = rs.context().query_devices()
        if len(devices) == 0:
            raise SourceError("realsense: no RealSense camera is connected")
        config = rs.config()
        if serial:
            config.enable_device(serial)
        rate = DEFAULT_FPS if fps is None else int(round(fps))
        config.enable_stream(rs.stream.color, COLOR_WIDTH, COLOR_HEIGHT, rs.format.rgb8, rate)
        self._pipeline = rs.pipeline()
        try:
            profile = self._pipeline.start(config)
        except RuntimeError as exc:
            raise SourceError(f"realsense: cannot start the colour stream ({exc})") from exc
        intr = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        self.intrinsics = CameraIntrinsics(intr.fx, intr.fy, intr.ppx, intr.ppy, intr.width, intr.height)
        self.frame_count = None

    def __iter__(self) -> Iterator[Frame]:
        index = 0
        while True:
            try:
                frames = self._pipeline.wait_for_frames(1000)
            except RuntimeError as exc:
                raise SourceError(f"realsense: no frame within 1 s ({exc})") from exc
            color = frames.get_color_frame()
            image = np.asanyarray(color.get_data()).copy()
            yield Frame(image=image, timestamp=time.monotonic(), index=index, intrinsics=self.intrinsics)
            index += 1

    def close(self) -> None:
        self._pipeline.stop()


@SOURCES.register(NoSettings, "an Intel RealSense's colour stream (realsense: or realsense:SERIAL)")
def open_realsense(serial: str, config: NoSettings, options: SourceOptions) -> RealSenseSource:
    return RealSenseSource(serial, fps=options.fps)
