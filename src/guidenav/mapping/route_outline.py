"""A route's keyframes as its rows tell them, without a blob decoded: what the review page
draws (position, distance, stored quality, landmarks, stored size) for a route of any length.

A 6000-keyframe route reads in well under a second this way, where reading it whole decodes
6000 JPEGs and checks every blob (``checks.inspect_route``, which repeat and ``map check``
still run). The lengths of the blobs come from SQLite's record headers, not the blobs. A
keyframe whose numbers or annotations are damaged, or a gap in the numbering, is a one-line
MapFileError that says to run ``map check``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from guidenav.errors import MapFileError
from guidenav.mapping.connection import MapConnection
from guidenav.mapping.map_blobs import decode_annotations, numbers_problem
from guidenav.mapping.route_rows import check_numbering, route_row
from guidenav.types import Pose2D


@dataclass(frozen=True)
class KeyframeOutline:
    index: int
    distance_m: float
    odometry: Pose2D | None  # the teach odometry (None where the route was taught without it)
    quality: float  # the score the teach's quality gate gave it, in [0, 1]
    landmarks: tuple[dict[str, Any], ...]
    stored_bytes: int  # image, descriptor and 3D points: what dropping it saves


def route_outline(conn: MapConnection, name: str) -> list[KeyframeOutline]:
    """Every keyframe of route ``name``, in index order, from its rows alone."""
    route_id = route_row(conn, name)[0]
    check_numbering(conn, route_id, name)
    points = (
        "COALESCE((SELECT LENGTH(s.xyz) + LENGTH(s.keypoints) + LENGTH(s.descriptors) "
        "FROM keyframe_structure s WHERE s.keyframe_id = k.id), 0)"
        if conn.has_structure_tables
        else "0"
    )
    rows = conn.query(
        "SELECT k.idx, k.timestamp, k.source_index, k.x, k.y, k.yaw, k.distance_m, k.quality, "
        f"k.annotations, LENGTH(k.jpeg) + LENGTH(k.descriptor) + {points} "
        "FROM keyframes k WHERE k.route_id=? ORDER BY k.idx",
        (route_id,),
    )
    outline = []
    for idx, stamp, source, x, y, yaw, distance, quality, notes, size in rows:
        annotations, wrong_notes = decode_annotations(notes)
        wrong = wrong_notes or numbers_problem(stamp, source, distance, quality, (x, y, yaw))
        if wrong:
            raise MapFileError(
                f"{conn.path}: route {name!r} keyframe {idx}: {wrong}; "
                f"`guidenav map check {conn.path} {name}` lists every problem"
            )
        outline.append(
            KeyframeOutline(
                index=idx,
                distance_m=float(distance),
                odometry=Pose2D(x, y, yaw) if x is not None else None,
                quality=float(quality),
                landmarks=tuple(annotations.get("landmarks", [])),
                stored_bytes=int(size or 0),
            )
        )
    return outline
