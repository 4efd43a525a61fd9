"""The map file: one SQLite database (stdlib ``sqlite3``) holding a library of taught routes.

Why SQLite: transactional writes, so ``teach`` commits each keyframe as it goes and a crash
(even SIGKILL) leaves the last committed state readable; one portable file; inspectable with
any SQLite tool; and no pickle anywhere (see map_blobs for how images, descriptors and 3D points
are stored). Every way a file can be wrong (missing, truncated, garbage, a newer schema, an
unknown route, keyframes built by another descriptor configuration, a gap in a route's keyframe
numbering) is a one-line MapFileError.

``MapStore`` is what the rest of GuideNav opens; each of its methods is one function of the open
file (``MapConnection``), with that function's parameters and docstring, in the module that
does that kind of work:

- connection: opening, checking and upgrading the file, transactions, route revisions;
- reader: a route as a ``TopoMap``, its stored images, where its teach stands;
- writer: what teach writes, and the repairs of ``map check --repair``;
- checks: every problem of a route (``inspect_route``), what repeat and ``map check`` refuse;
- statistics: a route's summary and sizes (``RouteInfo``);
- route_outline: a route's keyframes from their rows, no blob decoded (the review page);
- route_edits: drop and restore keyframes, landmarks, rename (guarded by the route's revision).

Below them: map_file (how the file is opened, journalled and recovered after a crash),
map_schema (the tables and their migrations), map_blobs (how each blob is encoded and checked)
and route_rows (a route's rows before any blob is decoded).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

from guidenav.mapping import checks, reader, route_edits, route_outline, route_rows, statistics, writer
from guidenav.mapping.connection import MapConnection


def _on_connection(function: Callable[..., Any]) -> Callable[..., Any]:
    """``function(connection, ...)`` as a method of the store: ``store.name(...)``."""

    @functools.wraps(function)
    def method(self: MapStore, *args: Any, **kwargs: Any) -> Any:
        return function(self.connection, *args, **kwargs)

    return method


class MapStore:
    """A map file. ``MapStore(path)`` opens an existing one; ``create=True`` also makes a new one;
    ``read_only=True`` refuses every write (``map review --read-only``). ``connection`` is the open
    file (its schema version, whether it has checksums yet, the SQLite connection itself)."""

    def __init__(self, path: str | Path, create: bool = False, read_only: bool = False) -> None:
        self.connection = MapConnection(path, create, read_only)

    # -- the file ---------------------------------------------------------------------------
    @property
    def path(self) -> Path:
        return self.connection.path

    @property
    def revision_after_write(self) -> str | None:
        """The revision of the route the last guarded edit changed."""
        return self.connection.revision_after_write

    creation_info = _on_connection(MapConnection.creation_info)
    close = _on_connection(MapConnection.close)

    def __enter__(self) -> MapStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- reading ----------------------------------------------------------------------------
    route_names = _on_connection(route_rows.route_names)
    staging_routes = _on_connection(reader.staging_routes)
    teach_state = _on_connection(reader.teach_state)
    load_route = _on_connection(reader.load_route)
    keyframe_indices = _on_connection(reader.keyframe_indices)
    keyframe_jpeg = _on_connection(reader.keyframe_jpeg)
    keyframe_jpegs = _on_connection(reader.keyframe_jpegs)
    route_info = _on_connection(statistics.route_info)
    route_outline = _on_connection(route_outline.route_outline)

    # -- checking ---------------------------------------------------------------------------
    inspect_route = _on_connection(checks.inspect_route)
    verify_route = _on_connection(checks.verify_route)
    drop_problems = _on_connection(checks.drop_problems)
    checksum_damage = _on_connection(checks.checksum_damage)
    unverified_blobs = _on_connection(checks.unverified_blobs)
    numbering_gap = _on_connection(checks.route_numbering_gap)

    # -- writing ----------------------------------------------------------------------------
    begin_route = _on_connection(writer.begin_route)
    add_keyframe = _on_connection(writer.add_keyframe)
    finish_route = _on_connection(writer.finish_route)
    delete_route = _on_connection(writer.delete_route)
    set_structure = _on_connection(writer.set_structure)
    add_checksums = _on_connection(writer.add_checksums)
    renumber = _on_connection(writer.renumber)

    # -- editing ----------------------------------------------------------------------------
    route_revision = _on_connection(route_edits.route_revision)
    drop_keyframes = _on_connection(route_edits.drop_keyframes)
    removed_keyframes = _on_connection(route_edits.removed_keyframes)
    restore_keyframes = _on_connection(route_edits.restore_keyframes)
    annotate = _on_connection(route_edits.annotate)
    remove_landmark = _on_connection(route_edits.remove_landmark)
    rename_route = _on_connection(route_edits.rename_route)
