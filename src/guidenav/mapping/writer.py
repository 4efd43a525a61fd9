"""Writing routes into a map file: what teach writes, and the repairs ``map check --repair`` makes.

Teach commits each keyframe as it goes (``add_keyframe``), so a crash, even SIGKILL, leaves the
last committed state readable. ``begin_route`` records the teach process (host, pid, start time)
in ``route_writers`` until ``finish_route``, so that listings can tell a route being taught from
an interrupted teach.

Overwriting a route is atomic: ``begin_route(..., overwrite=True)`` on an existing name teaches
into a hidden *staging* route, and ``finish_route`` swaps it in and drops the old one in one
transaction. A teach killed midway thus leaves the old route as it was; its staging route stays
hidden from listings and is removed by the next teach of the same name.

Schema 2 adds the route's metric structure (built at the end of teach, see mapping.structure):
per keyframe its refined path pose and its 3D points, in the table ``keyframe_structure`` (one
row per keyframe, deleted with it), and per route the scale source and how the structure was
built (``set_structure``).
"""

from __future__ import annotations

import json
import os
import platform
from typing import Any

import numpy as np

from guidenav.errors import MapFileError
from guidenav.mapping.checks import unverified_blobs, verify_route
from guidenav.mapping.connection import MapConnection, utc_now
from guidenav.mapping.map_blobs import KeyframeImageConfig, checksum, encode_keyframe_image, encode_points
from guidenav.mapping.map_file import process_start
from guidenav.mapping.map_schema import KEYFRAME_CHECKSUMS, STAGING_PREFIX, WRITERS_TABLE
from guidenav.mapping.reader import teach_state
from guidenav.mapping.route_names import check_route_name
from guidenav.mapping.route_rows import route_row, structure_rows
from guidenav.types import CameraIntrinsics, Keyframe, KeyframePoints, Pose2D


def begin_route(
    conn: MapConnection,
    name: str,
    *,
    source: str,
    descriptor_name: str,
    descriptor_config: dict[str, Any],
    fingerprint: str,
    descriptor_dim: int,
    selector_name: str,
    selector_config: dict[str, Any],
    intrinsics: CameraIntrinsics | None,
    overwrite: bool = False,
) -> str:
    """Register a new, still incomplete route and return the name to add its keyframes under.

    An existing name is an error unless ``overwrite``; then the returned name is a hidden
    staging route that ``finish_route`` swaps in, so the old route survives until then.
    """
    check_route_name(name)
    exists = bool(conn.query("SELECT 1 FROM routes WHERE name=?", (name,)))
    if exists and not overwrite:
        raise _exists_error(conn, name)
    target = STAGING_PREFIX + name if exists else name
    k = intrinsics
    cam = (k.fx, k.fy, k.cx, k.cy, k.width, k.height) if k else (None,) * 6
    conn.write(
        [
            # A leftover staging route is an overwrite of this name that was interrupted.
            (
                "DELETE FROM keyframes WHERE route_id IN (SELECT id FROM routes WHERE name=?)",
                (STAGING_PREFIX + name,),
            ),
            ("DELETE FROM routes WHERE name=?", (STAGING_PREFIX + name,)),
            (
                "INSERT INTO routes (name, created_at, source, complete, descriptor_name, "
                "descriptor_config, "
                "descriptor_fingerprint, descriptor_dim, selector_name, selector_config, "
                "fx, fy, cx, cy, camera_width, camera_height) "
                "VALUES (?, ?, ?, 0, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    target,
                    utc_now(),
                    source,
                    descriptor_name,
                    json.dumps(descriptor_config, sort_keys=True),
                    fingerprint,
                    descriptor_dim,
                    selector_name,
                    json.dumps(selector_config, sort_keys=True),
                    *cam,
                ),
            ),
            *_writer_record(target),
        ]
    )
    return target


def _exists_error(conn: MapConnection, name: str) -> MapFileError:
    """Why ``name`` cannot be taught again without ``--overwrite``, saying whether the route
    there is complete: a teach killed midway leaves an incomplete one, and the user should
    know that what they would keep is not a whole route."""
    state = teach_state(conn, name)
    where = f"route {name!r} in {conn.path}"
    if state == "complete":
        return MapFileError(f"{where} already exists; pass --overwrite to replace it")
    if state == "being taught":
        return MapFileError(f"{where} is being taught right now by another process")
    return MapFileError(
        f"{where} already exists but is incomplete ({state}: its teach stopped before the end); "
        f"pass --overwrite to teach it again, or see `guidenav map check {conn.path} {name}`"
    )


def _writer_record(route: str) -> list[tuple[str, tuple]]:
    """Statements that record this process as the teach of ``route``, for ``teach_state``."""
    pid = os.getpid()
    return [
        (WRITERS_TABLE, ()),
        (
            "INSERT OR REPLACE INTO route_writers (route_id, host, pid, process_start, started_at) "
            "SELECT id, ?, ?, ?, ? FROM routes WHERE name=?",
            (platform.node(), pid, process_start(pid) or "", utc_now(), route),
        ),
    ]


def add_keyframe(
    conn: MapConnection, route: str, keyframe: Keyframe, image_config: KeyframeImageConfig
) -> None:
    """Append one keyframe and commit it, so it survives a crash of the teach run."""
    route_id, _, _, _, dim, *_ = route_row(conn, route)
    descriptor = np.asarray(keyframe.descriptor, dtype=np.float32).ravel()
    if descriptor.shape != (dim,) or not np.all(np.isfinite(descriptor)):
        raise MapFileError(f"keyframe descriptor must be {dim} finite numbers, got shape {descriptor.shape}")
    odom = keyframe.odometry
    jpeg = encode_keyframe_image(keyframe.image, image_config)
    blob = descriptor.astype("<f2").tobytes()
    conn.write(
        [
            (
                "INSERT INTO keyframes (route_id, idx, timestamp, source_index, jpeg, descriptor, "
                "x, y, yaw, distance_m, quality, annotations, jpeg_crc, descriptor_crc) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    route_id,
                    keyframe.index,
                    keyframe.timestamp,
                    keyframe.source_index,
                    jpeg,
                    blob,
                    *((odom.x, odom.y, odom.yaw) if odom else (None, None, None)),
                    keyframe.distance_m,
                    keyframe.quality,
                    json.dumps(keyframe.annotations, sort_keys=True),
                    checksum(jpeg),
                    checksum(blob),
                ),
            )
        ]
    )


def finish_route(conn: MapConnection, route: str) -> str:
    """Mark ``route`` (a name from ``begin_route``) complete; a staging route replaces the
    route it stands in for, in the same transaction. Returns the final name."""
    route_id = route_row(conn, route)[0]
    done = [(WRITERS_TABLE, ()), ("DELETE FROM route_writers WHERE route_id=?", (route_id,))]
    if not route.startswith(STAGING_PREFIX):
        conn.write([("UPDATE routes SET complete=1 WHERE id=?", (route_id,)), *done])
        return route
    name = route[len(STAGING_PREFIX) :]
    old = "(SELECT id FROM routes WHERE name=?)"
    conn.write(
        [
            (f"DELETE FROM keyframes WHERE route_id IN {old}", (name,)),
            ("DELETE FROM routes WHERE name=?", (name,)),
            ("UPDATE routes SET name=?, complete=1 WHERE id=?", (name, route_id)),
            *done,
        ]
    )
    return name


def delete_route(conn: MapConnection, route: str) -> None:
    route_id = route_row(conn, route)[0]
    conn.write(
        [
            ("DELETE FROM keyframes WHERE route_id=?", (route_id,)),
            ("DELETE FROM routes WHERE id=?", (route_id,)),
        ]
    )


def set_structure(
    conn: MapConnection,
    route: str,
    scale_source: str,
    path_poses: list[Pose2D | None],
    points: list[KeyframePoints | None],
    info: dict[str, Any] | None = None,
    encoding: str = "int4",
) -> None:
    """Store a route's structure (one entry per keyframe, in index order) in one transaction,
    replacing any it had."""
    from guidenav.mapping.structure_config import ROUTE_SCALE_SOURCES  # not at import: it loads perception

    if scale_source not in ROUTE_SCALE_SOURCES:
        raise MapFileError(
            f"scale source must be one of {', '.join(ROUTE_SCALE_SOURCES)}, got {scale_source!r}"
        )
    route_id = route_row(conn, route)[0]
    ids = [r[0] for r in conn.query("SELECT id FROM keyframes WHERE route_id=? ORDER BY idx", (route_id,))]
    if len(path_poses) != len(ids) or len(points) != len(ids):
        raise MapFileError(
            f"route {route!r} has {len(ids)} keyframes but the structure has {len(path_poses)} poses "
            f"and {len(points)} point sets"
        )
    description = {**(info or {}), "descriptor_encoding": encoding}
    statements: list[tuple[str, tuple]] = [
        (
            "DELETE FROM keyframe_structure WHERE keyframe_id IN (SELECT id FROM keyframes WHERE route_id=?)",
            (route_id,),
        ),
        (
            "UPDATE routes SET scale_source=?, structure=? WHERE id=?",
            (scale_source, json.dumps(description, sort_keys=True), route_id),
        ),
    ]
    for kf_id, pose, pts in zip(ids, path_poses, points, strict=True):
        if pose is None and pts is None:
            continue
        if pose is not None and not all(np.isfinite(v) for v in (pose.x, pose.y, pose.yaw)):
            raise MapFileError("path poses must be finite")
        empty = KeyframePoints(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros((0, 0)))
        n, dim, xyz, uv, desc = encode_points(pts if pts is not None else empty, encoding)
        statements.append(
            (
                "INSERT INTO keyframe_structure (keyframe_id, path_x, path_y, path_yaw, point_count, "
                "descriptor_dim, xyz, keypoints, descriptors, xyz_crc, keypoints_crc, descriptors_crc) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    kf_id,
                    *((pose.x, pose.y, pose.yaw) if pose else (None, None, None)),
                    n,
                    dim,
                    xyz,
                    uv,
                    desc,
                    *(checksum(b) for b in (xyz, uv, desc)),
                ),
            )
        )
    conn.write(statements)


def add_checksums(conn: MapConnection, name: str) -> int:
    """Store the checksums a route taught before schema 3 lacks, in one transaction (which
    also upgrades the file); returns how many. Refused while the route has any problem:
    a checksum would vouch for what is already damaged."""
    problems = verify_route(conn, name)
    if problems:
        raise MapFileError(
            f"{conn.path}: route {name!r} has {len(problems)} problem(s); checksums are added only "
            "to a route that passes map check"
        )
    missing = unverified_blobs(conn, name)
    if not missing:
        return 0
    route_id = route_row(conn, name)[0]
    keyframes = conn.query(
        f"SELECT id, jpeg, descriptor, {conn.checksum_columns(KEYFRAME_CHECKSUMS)} "
        "FROM keyframes WHERE route_id=?",
        (route_id,),
    )
    statements = [
        (
            "UPDATE keyframes SET jpeg_crc=?, descriptor_crc=? WHERE id=?",
            (
                old_jpeg if old_jpeg is not None else checksum(jpeg),
                old_blob if old_blob is not None else checksum(blob),
                kf_id,
            ),
        )
        for kf_id, jpeg, blob, old_jpeg, old_blob in keyframes
        if old_jpeg is None or old_blob is None
    ]
    for kf_id, row in structure_rows(conn, route_id, name)[2].items():
        blobs, stored = row[5:8], row[8:]
        if any(v is None for v in stored):
            sums = tuple(
                old if old is not None else checksum(b) for b, old in zip(blobs, stored, strict=True)
            )
            statements.append(
                (
                    "UPDATE keyframe_structure SET xyz_crc=?, keypoints_crc=?, descriptors_crc=? "
                    "WHERE keyframe_id=?",
                    (*sums, kf_id),
                )
            )
    conn.write(statements)
    return missing


def renumber(conn: MapConnection, name: str) -> int:
    """Renumber a route's keyframes 0..N-1 in index order (one transaction); returns how many
    changed number. Nothing else changes: a keyframe keeps its image, distance and notes."""
    route_id = route_row(conn, name)[0]
    rows = conn.query("SELECT id, idx FROM keyframes WHERE route_id=? ORDER BY idx", (route_id,))
    if all(idx == new for new, (_, idx) in enumerate(rows)):
        return 0
    # First move every row above both the old and the new numbers, then into place: no step
    # collides with the UNIQUE (route_id, idx), whatever the old numbers were.
    low, high = rows[0][1], rows[-1][1]
    shift = high - low + 1 + max(0, len(rows) - low)
    statements = [("UPDATE keyframes SET idx = idx + ? WHERE route_id=?", (shift, route_id))]
    statements += [
        ("UPDATE keyframes SET idx=? WHERE id=?", (new, kf_id)) for new, (kf_id, _) in enumerate(rows)
    ]
    conn.write(statements)
    return sum(idx != new for new, (_, idx) in enumerate(rows))
