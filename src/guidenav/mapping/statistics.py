"""What a stored route amounts to, without decoding a blob: its length, keyframes, landmarks and
3D points, and the bytes each part takes (``map info``, ``map list``, the review page, the teach
benchmark's MB/km).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from guidenav.errors import MapFileError
from guidenav.mapping.connection import MapConnection
from guidenav.mapping.reader import teach_state
from guidenav.mapping.route_rows import (
    SCHEMA_1_STRUCTURE,
    json_object,
    numbering_gap,
    route_row,
)


@dataclass(frozen=True)
class RouteInfo:
    """A route's summary (``route_info``)."""

    name: str
    keyframes: int
    length_m: float
    stored_bytes: int  # JPEG + descriptor + 3D point blobs of this route
    has_odometry: bool
    complete: bool
    created_at: str
    source: str
    descriptor_name: str
    descriptor_config: dict[str, Any]
    fingerprint: str
    selector_name: str
    landmarks: int
    scale_source: str = "none"  # of the 3D points: odometry | ground_plane | none
    keyframes_with_points: int = 0
    points: int = 0  # 3D points over all keyframes
    points_bytes: int = 0  # of which the 3D points take this many bytes
    structure: dict[str, Any] = field(default_factory=dict)
    # stored bytes by what they hold: keyframe images, global descriptors, point xyz / keypoints / descriptors
    bytes_by_part: dict[str, int] = field(default_factory=dict)
    # complete | being taught | interrupted | "interrupted, or being taught on HOST"
    teach_state: str = "complete"
    numbering_gap: str = ""  # what is wrong with the keyframe numbering ("" when it is 0..N-1)

    @property
    def mean_points(self) -> float:
        """3D points per keyframe, over all keyframes."""
        return self.points / self.keyframes if self.keyframes else 0.0

    @property
    def megabytes(self) -> float:
        return self.stored_bytes / 1e6

    @property
    def mb_per_km(self) -> float | None:
        """Storage per km of route, known only where odometry measured the length."""
        if not self.has_odometry or self.length_m <= 0:
            return None
        return self.megabytes / (self.length_m / 1000.0)

    @property
    def mb_per_km_by_part(self) -> dict[str, float] | None:
        """``bytes_by_part`` per km of route; None where the length is not known."""
        if self.mb_per_km is None:
            return None
        return {part: n / 1e6 / (self.length_m / 1000.0) for part, n in self.bytes_by_part.items()}


def route_info(conn: MapConnection, name: str) -> RouteInfo:
    """The route's summary, read from its rows and the lengths of its blobs."""
    route_id = route_row(conn, name)[0]
    (created_at, source, complete, d_name, d_config, fp, selector) = conn.query(
        "SELECT created_at, source, complete, descriptor_name, descriptor_config, "
        "descriptor_fingerprint, "
        "selector_name FROM routes WHERE id=?",
        (route_id,),
    )[0]
    # a damaged (non-numeric) distance is left out of the length: ``map check`` names it
    numeric = "CASE WHEN typeof(distance_m) IN ('integer', 'real') THEN distance_m END"
    count, first_d, last_d, jpeg_bytes, descriptor_bytes, odom_count = conn.query(
        f"SELECT COUNT(*), MIN({numeric}), MAX({numeric}), "
        "COALESCE(SUM(LENGTH(jpeg)), 0), COALESCE(SUM(LENGTH(descriptor)), 0), "
        "COUNT(x) FROM keyframes WHERE route_id=?",
        (route_id,),
    )[0]
    parts = {"keyframe images": int(jpeg_bytes), "global descriptors": int(descriptor_bytes)}
    scale_source, structure = "none", {}
    with_points = points = 0
    if conn.has_structure_tables:
        scale_source, structure_text = conn.query(
            "SELECT scale_source, structure FROM routes WHERE id=?", (route_id,)
        )[0]
        structure = json_object(conn, structure_text, name, "structure description")
        with_points, points, xyz_bytes, keypoint_bytes, point_descriptor_bytes = conn.query(
            "SELECT COALESCE(SUM(s.point_count > 0), 0), COALESCE(SUM(s.point_count), 0), "
            "COALESCE(SUM(LENGTH(s.xyz)), 0), COALESCE(SUM(LENGTH(s.keypoints)), 0), "
            "COALESCE(SUM(LENGTH(s.descriptors)), 0) "
            "FROM keyframe_structure s JOIN keyframes k ON k.id = s.keyframe_id WHERE k.route_id=?",
            (route_id,),
        )[0]
        parts["point xyz"] = int(xyz_bytes)
        parts["point keypoints"] = int(keypoint_bytes)
        parts["point descriptors"] = int(point_descriptor_bytes)
    else:
        structure = dict(SCHEMA_1_STRUCTURE)
    return RouteInfo(
        name=name,
        keyframes=count,
        length_m=float((last_d or 0.0) - (first_d or 0.0)),
        stored_bytes=sum(parts.values()),
        has_odometry=count > 0 and odom_count == count,
        complete=bool(complete),
        created_at=created_at,
        source=source,
        descriptor_name=d_name,
        descriptor_config=json_object(conn, d_config, name, "descriptor configuration"),
        fingerprint=fp,
        selector_name=selector,
        landmarks=_count_landmarks(conn, route_id),
        scale_source=scale_source,
        keyframes_with_points=int(with_points),
        points=int(points),
        points_bytes=sum(v for k, v in parts.items() if k.startswith("point ")),
        bytes_by_part=parts,
        structure=structure,
        teach_state=teach_state(conn, name),
        numbering_gap=numbering_gap(conn, route_id),
    )


def _count_landmarks(conn: MapConnection, route_id: int) -> int:
    marked = conn.query(
        "SELECT annotations FROM keyframes WHERE route_id=? AND annotations != '{}'", (route_id,)
    )
    total = 0
    for (text,) in marked:
        try:
            total += len(json.loads(text).get("landmarks", []))
        except (json.JSONDecodeError, AttributeError) as exc:
            raise MapFileError(f"{conn.path}: damaged keyframe annotations") from exc
    return total
