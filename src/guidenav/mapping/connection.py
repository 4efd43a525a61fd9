"""An open map file: the SQLite connection every part of the store reads and writes through.

``MapConnection`` opens a map file (map_file says how it is opened, journalled and recovered
after a crash), creates a new one with the schema (map_schema), checks an existing one (SQLite's
integrity check, that it is a GuideNav map, a schema this GuideNav knows) and runs every write as
one transaction.

An older file opens as it is: a schema-1 file's routes have no structure and say so, a schema-2
file's blobs are unverified. Readers stay read-only; the first write reopens the file read-write
and upgrades it to this schema in the same transaction as that write.

A guarded write (``guard``) first compares the route's revision with the one its caller read: the
review page names keyframes by index, and after another writer's drop an index means another
place, so an edit made from a stale view is refused with MapConflictError.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import platform
import sqlite3
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import TypeVar

from guidenav import __version__
from guidenav.errors import MapConflictError, MapFileError
from guidenav.mapping.map_file import (
    check_exists,
    check_may_write,
    open_reader,
    open_writer,
    read_header,
    sqlite_failure,
)
from guidenav.mapping.map_schema import SCHEMA, SCHEMA_VERSION, migration

T = TypeVar("T")


def utc_now() -> str:
    """The time stamps the map file stores: UTC, to the second."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _canonical_annotations(text: str) -> str:
    """Annotations as the revision sees them: parsed, with empty lists left out ("{}" and
    '{"landmarks": []}' say the same); text that does not parse is taken as it is."""
    try:
        parsed = json.loads(text)
    except json.JSONDecodeError:
        return text
    if isinstance(parsed, dict):
        parsed = {key: value for key, value in parsed.items() if value != []}
    return json.dumps(parsed, sort_keys=True)


class MapConnection:
    """One open map file. ``create=True`` also makes a new one; ``read_only=True`` refuses every
    write (``map review --read-only``)."""

    def __init__(self, path: str | Path, create: bool = False, read_only: bool = False) -> None:
        self.path = Path(path)
        self.read_only = read_only and not create
        exists = check_exists(self.path, create)
        wal_header = read_header(self.path) if exists else False
        self.db: sqlite3.Connection | None = None
        self.version = SCHEMA_VERSION  # of the file as it is on disk
        self.revision_after_write: str | None = None  # of the route the last guarded edit changed
        self._writable = False  # readers stay read-only until their first write
        self._kept: dict[object, object] = {}  # see ``kept``
        self._kept_version: int | None = None  # SQLite's data_version when _kept was last valid
        try:
            if exists and not create:
                self.db = open_reader(self.path, wal_header, recover=not self.read_only)
            else:
                check_may_write(self.path)
                self.db = open_writer(self.path)
                self._writable = True
            if exists:
                self._check()
            else:
                self._create()
        except (sqlite3.DatabaseError, MapFileError) as exc:
            self.close()
            if isinstance(exc, MapFileError):
                raise
            raise sqlite_failure(self.path, exc, "write" if self._writable else "read") from exc

    def _create(self) -> None:
        self.db.execute("BEGIN")
        for statement in SCHEMA.split(";"):
            if statement.strip():
                self.db.execute(statement)
        self.db.execute("INSERT INTO schema_version VALUES (?)", (SCHEMA_VERSION,))
        self.db.execute(
            "INSERT INTO creation_info VALUES (?, ?, ?)", (__version__, utc_now(), platform.node())
        )
        self.db.execute("COMMIT")

    def _check(self) -> None:
        problems = [row[0] for row in self.db.execute("PRAGMA quick_check")]
        if problems != ["ok"]:
            # SQLite's report runs over several lines, page after page: its start, on one line
            detail = " ".join(str(problems[0]).replace("*** in database main ***", "").split())
            raise MapFileError(f"{self.path} is damaged (SQLite integrity check: {detail[:100]})")
        tables = {row[0] for row in self.db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {"schema_version", "routes", "keyframes"} <= tables:
            raise MapFileError(f"{self.path} is an SQLite file but not a GuideNav map")
        version = self.db.execute("SELECT MAX(version) FROM schema_version").fetchone()[0]
        if not isinstance(version, int) or isinstance(version, bool) or version < 1:
            raise MapFileError(f"{self.path} is damaged (its schema version is {version!r}, not a number)")
        if version > SCHEMA_VERSION:
            raise MapFileError(
                f"{self.path} has map schema {version}, newer than this GuideNav's {SCHEMA_VERSION}; "
                "upgrade guidenav"
            )
        self.version = int(version)

    def query(self, sql: str, params: tuple = ()) -> list[tuple]:
        """All rows of one read; an SQLite failure is a one-line MapFileError."""
        try:
            return self.db.execute(sql, params).fetchall()
        except sqlite3.DatabaseError as exc:
            raise sqlite_failure(self.path, exc, "read") from exc

    def _become_writer(self) -> None:
        """Reopen read-write before the first write of a store opened for reading (readers stay
        read-only, see map_file); an old WAL-mode file is converted here."""
        if self._writable:
            return
        if self.read_only:
            raise MapFileError(f"{self.path} was opened read-only: edits are refused")
        check_may_write(self.path)
        try:
            writer = open_writer(self.path)
        except sqlite3.DatabaseError as exc:
            raise sqlite_failure(self.path, exc, "write") from exc
        self.db.close()
        self.db, self._writable = writer, True
        self._kept_version = None  # data_version counts per connection
        self.version = int(self.query("SELECT MAX(version) FROM schema_version")[0][0])

    def _rollback(self) -> None:
        """End a failed transaction (a failed COMMIT, e.g. on a full disk, leaves it open)."""
        if self.db.in_transaction:
            with contextlib.suppress(sqlite3.Error):
                self.db.execute("ROLLBACK")

    def write(self, statements: list[tuple[str, tuple]], guard: tuple[int, str, str] | None = None) -> None:
        """Run ``statements`` as one transaction: all of them land, or none.

        ``guard`` is (route id, route name, expected revision): inside the transaction, before any
        statement, the route must still be at that revision (see ``revision``), so an edit
        made from a stale view of the route is refused rather than applied to another keyframe.
        The first write to an older file upgrades it to this schema in the same transaction."""
        self._become_writer()
        self._kept.clear()  # whatever lands, or not, the values kept are read again
        migrate = self.version < SCHEMA_VERSION
        if migrate:
            statements = migration(self.version) + statements
        try:
            self.db.execute("BEGIN IMMEDIATE")
            if guard is not None and self.revision(guard[0]) != guard[2]:
                raise MapConflictError(
                    f"{self.path}: route {guard[1]!r} was changed by someone else since this view of it "
                    "was read; reload it and make the edit again"
                )
            for sql, params in statements:
                self.db.execute(sql, params)
            if guard is not None:  # read inside the transaction: no other writer can come between
                self.revision_after_write = self.revision(guard[0])
            self.db.execute("COMMIT")
        except BaseException as exc:
            self._rollback()
            if isinstance(exc, sqlite3.IntegrityError) and guard is not None:
                raise MapConflictError(
                    f"{self.path}: the edit of route {guard[1]!r} clashed with a change made elsewhere "
                    f"at the same time ({exc}); nothing was changed, reload and try again"
                ) from exc
            if isinstance(exc, sqlite3.DatabaseError):
                raise sqlite_failure(self.path, exc, "write") from exc
            raise
        if migrate:
            self.version = SCHEMA_VERSION

    def kept(self, key: object, read: Callable[[], T]) -> T:
        """``read()``, kept under ``key`` until the file changes: a write through this connection,
        or a commit by any other (another server, the CLI), which SQLite's ``PRAGMA data_version``
        reports. The review server asks for a route's revision on every image request; reading
        it goes over all of the route's keyframe rows, so on a long route it must be kept."""
        version = self.query("PRAGMA data_version")[0][0]
        if version != self._kept_version:
            self._kept.clear()
            self._kept_version = version
        if key not in self._kept:
            self._kept[key] = read()
        return self._kept[key]

    def revision(self, route_id: int) -> str:
        """A token that changes with every edit of the route: its name, and which keyframes it has,
        in what order, with what landmarks.

        Over what identifies each keyframe (its frame in the teach stream, its stamp) rather than
        its row id, which a restored keyframe does not get back, and over its landmarks as
        parsed, so that undoing an edit brings the route back to the revision it had."""
        name, complete = self.query("SELECT name, complete FROM routes WHERE id=?", (route_id,))[0]
        rows = self.query(
            "SELECT idx, source_index, timestamp, annotations FROM keyframes WHERE route_id=? ORDER BY idx",
            (route_id,),
        )
        content = [(idx, src, stamp, _canonical_annotations(notes)) for idx, src, stamp, notes in rows]
        digest = hashlib.sha1(json.dumps([name, complete, content]).encode())
        return digest.hexdigest()[:16]

    @property
    def has_structure_tables(self) -> bool:
        """False for a schema-1 file not yet written to: its routes were taught without 3D points."""
        return self.version >= 2

    @property
    def has_checksums(self) -> bool:
        """False for a file of schema 2 or older not yet written to: its blobs have no checksums."""
        return self.version >= 3

    def checksum_columns(self, columns: tuple[str, ...], prefix: str = "") -> str:
        """The SELECT list of ``columns`` (checksums), NULL each in a file that has none yet."""
        return ", ".join(prefix + c if self.has_checksums else "NULL" for c in columns)

    def has_table(self, name: str) -> bool:
        return bool(self.query("SELECT 1 FROM sqlite_master WHERE type='table' AND name=?", (name,)))

    def creation_info(self) -> dict[str, str]:
        rows = self.query("SELECT guidenav_version, created_at, host FROM creation_info")
        return dict(zip(("guidenav_version", "created_at", "host"), rows[0], strict=True)) if rows else {}

    def close(self) -> None:
        if self.db is not None:
            self.db.close()
