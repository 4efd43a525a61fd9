"""The edits of a taught route: drop keyframes (and put them back), mark and remove landmarks,
rename. Each is a function of the open file (``MapConnection``), which ``MapStore`` offers as a
method; they use the store's reads and its guarded transaction (``MapConnection.write``), so
this module holds only what an edit decides.

Each edit is one transaction. ``expect_revision`` (from ``route_revision``) makes it refuse,
with MapConflictError, a route that changed since the caller looked at it: the review page names
keyframes by index, and after another writer's drop an index means another place.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from guidenav.errors import MapFileError
from guidenav.mapping.connection import MapConnection
from guidenav.mapping.map_schema import (
    KEYFRAME_CHECKSUMS,
    KEYFRAME_COLUMNS,
    LANDMARKS,
    MAX_LANDMARK_OFFSET_M,
    STRUCTURE_CHECKSUMS,
    STRUCTURE_COLUMNS,
    columns_with_checksums,
    offset_value,
)
from guidenav.mapping.reader import keyframe_indices
from guidenav.mapping.route_names import check_route_name
from guidenav.mapping.route_rows import check_numbering, route_row


@dataclass(frozen=True)
class RemovedKeyframes:
    """The stored rows of keyframes about to be dropped, so that the drop can be undone."""

    route: str
    rows: tuple[tuple[tuple, tuple | None], ...]  # (keyframe columns, structure columns or None)
    # the columns read (keyframes', structure's): with their checksums from schema 3 on
    columns: tuple[str, str] = (KEYFRAME_COLUMNS, STRUCTURE_COLUMNS)

    @property
    def indices(self) -> list[int]:
        return [values[0] for values, _ in self.rows]


def route_revision(conn: MapConnection, route: str) -> str:
    """A token that changes with every edit of the route: its name, and which keyframes it has,
    in what order, with what landmarks. Reading it touches no image, and it is kept until the
    file changes (``MapConnection.kept``): asking again costs one pragma, however long the route.
    Guarded writes never use the kept one: they read it again inside their transaction."""
    return conn.kept(("revision", route), lambda: conn.revision(route_row(conn, route)[0]))


def drop_keyframes(
    conn: MapConnection, route: str, indices: list[int], expect_revision: str | None = None
) -> int:
    """Remove keyframes and renumber the rest 0..N-1 in one transaction; returns how many remain.

    Distances along the route, odometry and annotations stay with their keyframes: they are
    facts about the place, not about its position in the list.
    """
    route_id = route_row(conn, route)[0]
    expect_revision = expect_revision or conn.revision(route_id)  # what the checks below read
    existing = keyframe_indices(conn, route)
    missing = sorted(set(indices) - set(existing))
    if missing:
        raise MapFileError(f"route {route!r} has no keyframe {missing[0]} (it has 0..{len(existing) - 1})")
    keep = [i for i in existing if i not in set(indices)]
    if not keep:
        raise MapFileError(
            f"dropping all keyframes would leave route {route!r} empty; use a new teach instead"
        )
    statements = [
        ("DELETE FROM keyframes WHERE route_id=? AND idx=?", (route_id, i)) for i in sorted(set(indices))
    ]
    # Ascending order never collides with the UNIQUE (route_id, idx): new <= old for every row.
    statements += [
        ("UPDATE keyframes SET idx=? WHERE route_id=? AND idx=?", (new, route_id, old))
        for new, old in enumerate(keep)
        if new != old
    ]
    conn.write(statements, guard=(route_id, route, expect_revision))
    return len(keep)


def removed_keyframes(conn: MapConnection, route: str, indices: list[int]) -> RemovedKeyframes:
    """Everything stored for these keyframes, to put back with ``restore_keyframes`` after a
    ``drop_keyframes`` of the same indices (the review page's undo)."""
    route_id = route_row(conn, route)[0]
    check_numbering(conn, route_id, route)
    columns = (
        columns_with_checksums(KEYFRAME_COLUMNS, KEYFRAME_CHECKSUMS, conn.version),
        columns_with_checksums(STRUCTURE_COLUMNS, STRUCTURE_CHECKSUMS, conn.version),
    )
    rows = []
    for index in sorted(set(indices)):
        found = conn.query(
            f"SELECT id, {columns[0]} FROM keyframes WHERE route_id=? AND idx=?", (route_id, index)
        )
        if not found:
            raise MapFileError(f"route {route!r} has no keyframe {index}")
        structure = None
        if conn.has_structure_tables:
            stored = conn.query(
                f"SELECT {columns[1]} FROM keyframe_structure WHERE keyframe_id=?", (found[0][0],)
            )
            structure = stored[0] if stored else None
        rows.append((found[0][1:], structure))
    return RemovedKeyframes(route, tuple(rows), columns)


def restore_keyframes(
    conn: MapConnection, route: str, removed: RemovedKeyframes, expect_revision: str | None = None
) -> int:
    """Put dropped keyframes back at their old indices, moving the others up to make room, in one
    transaction; returns how many keyframes the route then has."""
    route_id = route_row(conn, route)[0]
    expect_revision = expect_revision or conn.revision(route_id)
    current = keyframe_indices(conn, route)
    back = [row[0][0] for row in removed.rows]
    total = len(current) + len(back)
    if any(not 0 <= i < total for i in back):
        raise MapFileError(f"route {route!r}: the keyframes to restore do not fit its {len(current)}")
    final = [i for i in range(total) if i not in set(back)]
    # Descending order never collides with the UNIQUE (route_id, idx): new >= old for every row.
    statements = [
        ("UPDATE keyframes SET idx=? WHERE route_id=? AND idx=?", (new, route_id, old))
        for old, new in reversed(list(enumerate(final)))
        if new != old
    ]
    keyframe_columns, structure_columns = removed.columns
    marks = ", ".join("?" * len(keyframe_columns.split(", ")))
    for values, structure in removed.rows:
        insert = f"INSERT INTO keyframes (route_id, {keyframe_columns}) VALUES (?, {marks})"
        statements.append((insert, (route_id, *values)))
        if structure is not None:
            statements.append(
                (
                    f"INSERT INTO keyframe_structure (keyframe_id, {structure_columns}) "
                    f"SELECT id, {', '.join('?' * len(structure))} FROM keyframes "
                    "WHERE route_id=? AND idx=?",
                    (*structure, route_id, values[0]),
                )
            )
    conn.write(statements, guard=(route_id, route, expect_revision))
    return total


def _annotations(conn: MapConnection, route_id: int, route: str, index: int) -> dict[str, Any]:
    check_numbering(conn, route_id, route)
    rows = conn.query("SELECT annotations FROM keyframes WHERE route_id=? AND idx=?", (route_id, index))
    if not rows:
        raise MapFileError(f"route {route!r} has no keyframe {index}")
    try:
        annotations = json.loads(rows[0][0])
    except json.JSONDecodeError as exc:
        raise MapFileError(f"route {route!r} keyframe {index}: annotations are damaged") from exc
    if not isinstance(annotations, dict) or not isinstance(annotations.get("landmarks", []), list):
        raise MapFileError(f"route {route!r} keyframe {index}: annotations are damaged")
    return annotations


def _set_annotations(
    conn: MapConnection, route_id: int, route: str, index: int, annotations: dict, expect_revision: str | None
) -> None:
    if annotations.get("landmarks") == []:  # the last one removed: as before the first was added
        annotations = {key: value for key, value in annotations.items() if key != "landmarks"}
    conn.write(
        [
            (
                "UPDATE keyframes SET annotations=? WHERE route_id=? AND idx=?",
                (json.dumps(annotations, sort_keys=True), route_id, index),
            )
        ],
        guard=(route_id, route, expect_revision),
    )


def annotate(
    conn: MapConnection,
    route: str,
    index: int,
    landmark: str,
    note: str = "",
    expect_revision: str | None = None,
    position: int | None = None,
    at_m: float = 0.0,
) -> dict[str, Any]:
    """Mark a landmark (curb, crossing, turn, door, destination) on keyframe ``index``, after the
    ones it has (or at ``position`` in its list). ``at_m``: the landmark's place is this far
    along the path past the keyframe (negative: before it), as when a trainer marks a curb
    where the robot stands rather than where the last keyframe was taken."""
    if landmark not in LANDMARKS:
        raise MapFileError(f"landmark must be one of {', '.join(LANDMARKS)}, got {landmark!r}")
    if offset_value(at_m) is None:
        raise MapFileError(
            f"a landmark's at_m must be a number within {MAX_LANDMARK_OFFSET_M:g} m of its keyframe, "
            f"got {at_m!r}"
        )
    route_id = route_row(conn, route)[0]
    expect_revision = expect_revision or conn.revision(route_id)
    annotations = _annotations(conn, route_id, route, index)
    entry: dict[str, Any] = {"type": landmark, **({"note": note} if note else {})}
    if at_m:
        entry["at_m"] = round(float(at_m), 3)
    landmarks = annotations.setdefault("landmarks", [])
    landmarks.insert(len(landmarks) if position is None else position, entry)
    _set_annotations(conn, route_id, route, index, annotations, expect_revision)
    return annotations


def remove_landmark(
    conn: MapConnection, route: str, index: int, position: int, expect_revision: str | None = None
) -> dict[str, Any]:
    """Remove the ``position``-th landmark (0-based, as ``map info``/``map show`` list them) of
    keyframe ``index``; returns the removed entry."""
    route_id = route_row(conn, route)[0]
    expect_revision = expect_revision or conn.revision(route_id)
    annotations = _annotations(conn, route_id, route, index)
    landmarks = annotations.get("landmarks", [])
    if not 0 <= position < len(landmarks):
        raise MapFileError(
            f"route {route!r} keyframe {index} has {len(landmarks)} landmark(s), no number {position}"
        )
    removed = landmarks.pop(position)
    _set_annotations(conn, route_id, route, index, annotations, expect_revision)
    return removed


def rename_route(conn: MapConnection, route: str, new_name: str, expect_revision: str | None = None) -> None:
    """Give a route another name (its keyframes, structure and teach record stay as they are)."""
    route_id = route_row(conn, route)[0]
    expect_revision = expect_revision or conn.revision(route_id)
    check_route_name(new_name)
    if new_name != route and conn.query("SELECT 1 FROM routes WHERE name=?", (new_name,)):
        raise MapFileError(f"{conn.path} already has a route {new_name!r}; choose another name")
    conn.write(
        [("UPDATE routes SET name=? WHERE id=?", (new_name, route_id))],
        guard=(route_id, route, expect_revision),
    )
