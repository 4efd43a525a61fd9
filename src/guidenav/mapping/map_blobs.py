"""The blobs of a map file: how keyframe images, descriptors and 3D points are encoded for
storage, decoded on load, and checked by ``map check``.

No pickle anywhere: images are JPEG blobs, descriptors float16 little-endian blobs, everything
else plain columns or JSON text (see map_store for the schema). A keyframe's 3D points are stored
compactly: xyz float16 metres (optical frame of their keyframe), keypoints uint16 in 1/8 pixel,
local descriptors none (the default: repeat finds each point again among the features it
extracts from the stored image, by its keypoint; see ``RouteMeasurer._association``), int8 (each
row scaled to +-127 and renormalised on load: the scale cancels in the cosine), int4 (scaled to
+-7, two to a byte, each row padded to whole bytes) or float16. Keyframe JPEGs are written with
optimised Huffman tables: about 9 % smaller on the demo route, with the same decoded pixels.

Decoding raises a one-line MapFileError naming the keyframe (``where``); the ``*_problem``
checks instead say what is wrong ("" where nothing is), so that ``map check`` can list every
problem of a route rather than stop at the first.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import cv2
import numpy as np

from guidenav.errors import MapFileError
from guidenav.types import KeyframePoints

if TYPE_CHECKING:
    from guidenav.mapping.map_store import KeyframeImageConfig

KEYPOINT_UNITS = 8  # stored keypoints are uint16 in 1/8 pixel: images up to 8191 pixels wide
DESCRIPTOR_ENCODINGS = ("none", "int8", "int4", "float16")


def _descriptor_bytes(encoding: str, dim: int) -> int | None:
    """Bytes one point's descriptor takes in ``encoding``; None for an unknown encoding."""
    if encoding == "none":
        return 0
    if encoding == "int4":
        return (dim + 1) // 2
    width = {"int8": 1, "float16": 2}.get(encoding)
    return None if width is None else width * dim


def _pack_int4(desc: np.ndarray) -> bytes:
    """Each row scaled to +-7 and stored as nibbles (value + 8), two to a byte, high nibble first."""
    n, dim = desc.shape
    peak = np.maximum(np.abs(desc).max(axis=1, keepdims=True), 1e-12) if n else np.ones((0, 1))
    nibbles = (np.round(desc / peak * 7.0) + 8).astype(np.uint8)
    if dim % 2:
        nibbles = np.concatenate([nibbles, np.full((n, 1), 8, np.uint8)], axis=1)
    return ((nibbles[:, 0::2] << 4) | nibbles[:, 1::2]).tobytes()


def _unpack_int4(blob: bytes, count: int, dim: int) -> np.ndarray:
    packed = np.frombuffer(blob, np.uint8).reshape(count, (dim + 1) // 2)
    nibbles = np.empty((count, 2 * packed.shape[1]), np.int16)
    nibbles[:, 0::2] = packed >> 4
    nibbles[:, 1::2] = packed & 0x0F
    return (nibbles[:, :dim] - 8).astype(np.float32)


def encode_keyframe_image(image: np.ndarray, config: KeyframeImageConfig) -> bytes:
    height, width = image.shape[:2]
    if width > config.max_width:
        image = cv2.resize(
            image,
            (config.max_width, max(1, round(height * config.max_width / width))),
            interpolation=cv2.INTER_AREA,
        )
    options = [cv2.IMWRITE_JPEG_QUALITY, config.jpeg_quality, cv2.IMWRITE_JPEG_OPTIMIZE, 1]
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), options)
    if not ok:
        raise MapFileError("cannot JPEG-encode a keyframe image")
    return buf.tobytes()


def _decode_jpeg(blob: bytes, where: str) -> np.ndarray:
    bgr = cv2.imdecode(np.frombuffer(blob, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise MapFileError(f"{where}: keyframe image is damaged")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _jpeg_problem(blob: object) -> tuple[str, tuple[int, int] | None]:
    """("", (width, height)) for a whole JPEG, else what is wrong with it. The end marker
    catches a truncated file that OpenCV still decodes (its missing part comes out flat grey)."""
    if not isinstance(blob, bytes) or not blob:
        return "image is not a JPEG blob", None
    bgr = cv2.imdecode(np.frombuffer(blob, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        return "image does not decode", None
    size = (int(bgr.shape[1]), int(bgr.shape[0]))
    if not blob.rstrip(b"\0").endswith(b"\xff\xd9"):
        return "image does not end with a JPEG end marker (truncated)", size
    return "", size


def _descriptor_problem(blob: object, dim: int) -> str:
    """What is wrong with a descriptor blob ("" where it holds ``dim`` finite float16 values)."""
    if not isinstance(blob, bytes) or len(blob) != 2 * dim:
        size = len(blob) if isinstance(blob, bytes) else 0
        return f"descriptor has {size} bytes, expected {2 * dim} ({dim} float16 values)"
    if not np.all(np.isfinite(np.frombuffer(blob, "<f2"))):
        return "descriptor is not finite"
    return ""


def encode_points(points: KeyframePoints, encoding: str = "int8") -> tuple[int, int, bytes, bytes, bytes]:
    """(count, descriptor dim, xyz, keypoints, descriptors) blobs of one keyframe's 3D points."""
    if encoding not in DESCRIPTOR_ENCODINGS:
        raise MapFileError(
            f"descriptor_encoding must be one of {', '.join(DESCRIPTOR_ENCODINGS)}, got {encoding!r}"
        )
    xyz = np.asarray(points.xyz, np.float32)
    uv = np.asarray(points.keypoints, np.float32)
    desc = np.asarray(points.descriptors, np.float32)
    n = len(xyz)
    dim = int(desc.shape[1]) if desc.ndim == 2 else 0
    if xyz.shape != (n, 3) or uv.shape != (n, 2) or desc.shape[0] != n or desc.ndim != 2:
        raise MapFileError(
            f"3D points need xyz (N, 3), keypoints (N, 2), descriptors (N, D); got {xyz.shape}, {uv.shape}, "
            f"{desc.shape}"
        )
    if not (np.all(np.isfinite(xyz)) and np.all(np.isfinite(uv)) and np.all(np.isfinite(desc))):
        raise MapFileError("3D points must be finite")
    if np.any(np.abs(xyz) > 60000.0):
        raise MapFileError("3D points lie beyond the float16 range of the map file")
    fixed = np.round(uv * KEYPOINT_UNITS)
    if np.any(fixed < 0) or np.any(fixed > np.iinfo(np.uint16).max):
        raise MapFileError(f"keypoints must lie in 0..{np.iinfo(np.uint16).max / KEYPOINT_UNITS:.0f} pixels")
    if encoding == "none":
        dim, coded = 0, b""
    elif encoding == "int8":
        peak = np.maximum(np.abs(desc).max(axis=1, keepdims=True), 1e-12) if n else np.ones((0, 1))
        coded = np.round(desc / peak * 127.0).astype(np.int8).tobytes()
    elif encoding == "int4":
        coded = _pack_int4(desc)
    else:
        coded = desc.astype("<f2").tobytes()
    return n, dim, xyz.astype("<f2").tobytes(), fixed.astype("<u2").tobytes(), coded


def decode_points(
    count: int, dim: int, xyz: bytes, keypoints: bytes, descriptors: bytes, encoding: str, where: str
) -> KeyframePoints:
    """The inverse of ``encode_points``; anything inconsistent is a one-line MapFileError."""
    width = _descriptor_bytes(encoding, max(dim, 0))
    if width is None:
        raise MapFileError(f"{where}: 3D points use an unknown descriptor encoding {encoding!r}")
    sizes = (len(xyz), len(keypoints), len(descriptors))
    if count < 0 or dim < 0 or sizes != (6 * count, 4 * count, width * count):
        raise MapFileError(f"{where}: 3D points are damaged (blob sizes {sizes} for {count} points)")
    points = np.frombuffer(xyz, "<f2").astype(np.float32).reshape(count, 3)
    uv = np.frombuffer(keypoints, "<u2").astype(np.float32).reshape(count, 2) / KEYPOINT_UNITS
    if encoding == "none":
        desc = np.zeros((count, 0), np.float32)
    elif encoding == "int4":
        desc = _unpack_int4(descriptors, count, dim)
    else:
        raw = np.frombuffer(descriptors, np.int8 if encoding == "int8" else "<f2").astype(np.float32)
        desc = raw.reshape(count, dim)
    norms = np.linalg.norm(desc, axis=1, keepdims=True) if dim else np.ones((count, 1), np.float32)
    if not (np.all(np.isfinite(points)) and np.all(np.isfinite(norms))) or np.any(norms <= 0):
        raise MapFileError(f"{where}: 3D points are damaged (non-finite or empty values)")
    return KeyframePoints(points, uv, desc / norms)


def _annotations_problem(text: object) -> str:
    try:
        return "" if isinstance(json.loads(text), dict) else "annotations are not a JSON object"
    except (TypeError, json.JSONDecodeError):
        return "annotations are damaged"


def _points_problem(row: tuple, encoding: str) -> str:
    """What is wrong with a keyframe_structure row, less its keyframe id ("" where it decodes)."""
    px, py, pyaw, count, pdim, xyz, uv, desc = row
    if px is not None and not all(isinstance(v, (int, float)) and np.isfinite(v) for v in (px, py, pyaw)):
        return "path pose is damaged"
    if not all(isinstance(b, bytes) for b in (xyz, uv, desc)):
        return "3D points are damaged (not blobs)"
    try:
        decode_points(int(count), int(pdim), xyz, uv, desc, encoding, "3D points")
    except (MapFileError, ValueError, TypeError) as exc:
        return str(exc).removeprefix("3D points: ")
    return ""
