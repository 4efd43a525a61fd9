"""Encoded images (JPEG, PNG, ...) to RGB arrays, refusing the damaged ones.

OpenCV decodes a JPEG cut off mid-file without an error: the missing rows come back flat
grey, and a teach stored such a frame as a keyframe. So the end markers are checked before
decoding (JPEG's end-of-image, PNG's IEND chunk), and whatever cannot be decoded is a
``FrameDefect`` naming the frame, which the sources hand on as a defective frame.
"""

from __future__ import annotations

import cv2
import numpy as np

from guidenav.errors import FrameDefect

_JPEG_START, _JPEG_END = b"\xff\xd8", b"\xff\xd9"
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def truncation(data: bytes) -> str:
    """Why ``data`` is a cut-off JPEG or PNG, or "" when its end marker is there."""
    if data[:2] == _JPEG_START and not data.rstrip(b"\x00").endswith(_JPEG_END):
        return "truncated JPEG (no end-of-image marker)"
    if data[:8] == _PNG_SIGNATURE and b"IEND" not in data[-12:]:
        return "truncated PNG (no IEND chunk)"
    return ""


def decode_image_bytes(data: bytes, what: str) -> np.ndarray:
    """``data`` as RGB uint8 (H, W, 3); empty, truncated or undecodable is a FrameDefect."""
    if not data:
        raise FrameDefect(f"{what}: empty image")
    cut = truncation(data)
    if cut:
        raise FrameDefect(f"{what}: {cut}")
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None or bgr.size == 0:
        raise FrameDefect(f"{what}: cannot decode the image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
