"""Optional rerun recording of a repeat run (``--rerun out.rrd``), saved to a file, never a viewer.

Logged per tick on the ``tick`` timeline (the loop's tick number, as in the telemetry) and the
``wall_time`` one (the tick's stamp): the current image, the subgoal keyframe, the belief over
nodes (bar chart), the relative pose (an arrow in the robot's ground plane and scalars), the
command (v, w scalars) and the tick's events (``events``, joined by ";" as in the telemetry).
The current image is logged as a JPEG (``rr.EncodedImage``), only on ticks with a fresh
frame, and the subgoal keyframe only when the subgoal changes: raw images, and the keyframe
again on every frame, made 6.1 MB of 21 frames (about 10 GB an hour at 10 Hz). Needs
rerun-sdk 0.23 or later (``set_time``, ``rr.Scalars``).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from guidenav.errors import GuideNavError
from guidenav.output_paths import OutputFile, RunFiles
from guidenav.repeat.result import StepResult, TickStamp

JPEG_QUALITY = 85  # of the logged images: a tenth of the raw bytes, and the viewer decodes it


class RerunLogger:
    def __init__(self, path: str | Path | OutputFile, keyframe_images: list[np.ndarray]) -> None:
        try:
            import rerun as rr
        except ImportError as exc:
            raise GuideNavError("--rerun needs rerun-sdk (install guidenav[rerun])") from exc
        out = path if isinstance(path, OutputFile) else RunFiles().output(path, "--rerun")
        self._rr = rr
        self.path = out.path
        self._keyframes = keyframe_images
        self._stream = rr.RecordingStream("guidenav_repeat")
        # rerun opens the path itself: a fresh file is renamed there first, so an old file or a
        # symlink at the path is replaced rather than written through (see guidenav.output_paths)
        out.create_fresh()
        try:
            self._stream.save(str(self.path))
        except Exception as exc:  # rerun raises its own error types for unwritable paths
            raise GuideNavError(f"cannot write the rerun recording {self.path}: {exc}") from exc
        self._shown_subgoal: int | None = None

    def log(
        self, stamp: TickStamp, image: np.ndarray | None, result: StepResult, events: tuple[str, ...]
    ) -> None:
        """One tick, on the ``tick`` timeline at the loop's own number (the telemetry's ``tick``)
        and on ``wall_time`` at its stamp; ``events``: the tick's, as every sink gets them."""
        rr, rec = self._rr, self._stream
        rec.set_time("tick", sequence=stamp.tick)
        rec.set_time("wall_time", timestamp=stamp.wall_time_s)
        belief, pose, cmd = result.belief, result.pose, result.command
        if image is not None:
            rec.log("camera/current", self._jpeg(image))
        subgoal = belief.subgoal if belief is not None else None
        if subgoal is not None and subgoal != self._shown_subgoal and 0 <= subgoal < len(self._keyframes):
            rec.log("camera/subgoal", self._jpeg(self._keyframes[subgoal]))
            self._shown_subgoal = subgoal
        if belief is not None:
            if belief.probabilities is not None:
                rec.log("belief/nodes", rr.BarChart(np.asarray(belief.probabilities, dtype=np.float32)))
            rec.log("belief/node", rr.Scalars(float(belief.node)))
            rec.log("belief/confidence", rr.Scalars(float(belief.confidence)))
            rec.log("belief/state", rr.TextLog(belief.state.value))
        if pose is not None and pose.valid and pose.pose is not None:
            p = pose.pose
            rec.log("pose/arrow", rr.Arrows2D(origins=[[0.0, 0.0]], vectors=[[p.x, p.y]]))
            rec.log("pose/x", rr.Scalars(p.x))
            rec.log("pose/y", rr.Scalars(p.y))
            rec.log("pose/yaw", rr.Scalars(p.yaw))
        rec.log("command/v", rr.Scalars(cmd.v))
        rec.log("command/w", rr.Scalars(cmd.w))
        if events:
            rec.log("events", rr.TextLog(";".join(events)))  # joined as in the telemetry

    def _jpeg(self, image: np.ndarray):
        bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
        ok, blob = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if not ok:
            raise GuideNavError("cannot JPEG-encode an image for the rerun recording")
        return self._rr.EncodedImage(contents=blob.tobytes(), media_type="image/jpeg")

    def close(self) -> None:
        self._stream.flush()
        self._stream.disconnect()
