"""The review page's edits, each one ``MapStore`` transaction, with undo for the session.

The page and the CLI share the same ``MapStore`` calls (``drop_keyframes``, ``annotate``,
``remove_landmark``, ``rename_route``), so they cannot disagree on what an edit does. What the
page adds is undo: before a drop, the dropped keyframes' stored rows are kept in memory, and
undo puts them back at their old indices. Every edit, and every undo, carries the route and
revision the page showed: an edit must match the route as it is, and an undo the route as the
newest edit left it. Where another tab, server or the CLI changed the route in between, the
edit or undo is refused with a clear message instead of hitting the wrong keyframe, and a
refused undo keeps its entry.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from guidenav.errors import MapConflictError, MapFileError
from guidenav.mapping.route_edits import RemovedKeyframes
from guidenav.mapping.store import MapStore


@dataclass(frozen=True)
class Dropped:
    removed: RemovedKeyframes


@dataclass(frozen=True)
class LandmarkAdded:
    index: int
    position: int


@dataclass(frozen=True)
class LandmarkRemoved:
    index: int
    position: int
    entry: dict[str, Any]


@dataclass(frozen=True)
class Renamed:
    old_name: str


@dataclass(frozen=True)
class EditDone:
    """What an edit or undo left: the route's name and revision, one line for the page, and the
    keyframe the page should show next (one that exists)."""

    route: str
    revision: str
    message: str
    index: int = 0


@dataclass(frozen=True)
class _UndoEntry:
    route: str  # the route's name after the edit
    revision: str  # the route's revision right after the edit
    edit: Dropped | LandmarkAdded | LandmarkRemoved | Renamed
    message: str


class EditSession:
    """Edits of one map file by one review server, and their undo stack (newest last)."""

    def __init__(self, store: MapStore) -> None:
        self.store = store
        self._undo: list[_UndoEntry] = []

    @property
    def undo_label(self) -> str | None:
        """What undo would revert, or None when there is nothing to undo."""
        return self._undo[-1].message if self._undo else None

    def _done(self, route: str, edit, message: str, index: int) -> EditDone:
        revision = self.store.revision_after_write
        self._undo.append(_UndoEntry(route, revision, edit, message))
        return EditDone(route, revision, message, index)

    def drop(self, route: str, indices: list[int], revision: str) -> EditDone:
        # Read before the drop; the drop's revision check then proves nothing changed in between.
        removed = self.store.removed_keyframes(route, indices)
        remaining = self.store.drop_keyframes(route, indices, expect_revision=revision)
        message = f"dropped keyframe(s) {_listed(removed.indices)}; {remaining} keyframes remain"
        return self._done(route, Dropped(removed), message, min(removed.indices[0], remaining - 1))

    def add_landmark(self, route: str, index: int, landmark: str, note: str, revision: str) -> EditDone:
        annotations = self.store.annotate(route, index, landmark, note, expect_revision=revision)
        position = len(annotations["landmarks"]) - 1
        message = f"marked a {landmark} on keyframe {index}"
        return self._done(route, LandmarkAdded(index, position), message, index)

    def remove_landmark(self, route: str, index: int, position: int, revision: str) -> EditDone:
        entry = self.store.remove_landmark(route, index, position, expect_revision=revision)
        return self._done(
            route,
            LandmarkRemoved(index, position, entry),
            f"removed the {entry.get('type', '?')} mark of keyframe {index}",
            index,
        )

    def rename(self, route: str, new_name: str, revision: str) -> EditDone:
        self.store.rename_route(route, new_name, expect_revision=revision)
        return self._done(new_name, Renamed(route), f"renamed route {route!r} to {new_name!r}", 0)

    def undo(self, route: str, revision: str) -> EditDone:
        """Revert the newest edit, asked for by a page that shows ``route`` at ``revision``.

        Refused (MapConflictError) where that page is out of date, or the route was changed
        elsewhere since the edit: undoing then would revert another edit than the one the page
        names, or hit moved keyframes. A refused undo keeps its entry, and says so."""
        if not self._undo:
            raise MapConflictError("nothing to undo in this session")
        entry = self._undo[-1]
        self._check_undo(entry, route, revision)
        try:
            done = self._revert(entry)
        except MapConflictError as exc:  # another writer came between the check and the write
            raise MapConflictError(
                f"cannot undo ({entry.message}): route {entry.route!r} was changed elsewhere at the same "
                "moment; reload the page (the undo is kept)"
            ) from exc
        self._undo.pop()  # only once it is undone: a refused undo can be asked for again
        return done

    def _revert(self, entry: _UndoEntry) -> EditDone:
        store, route, edit, index = self.store, entry.route, entry.edit, 0
        message = f"undid: {entry.message}"
        if isinstance(edit, Dropped):
            total = store.restore_keyframes(route, edit.removed, expect_revision=entry.revision)
            index = edit.removed.indices[0]
            listed = _listed(edit.removed.indices)
            message = f"undid: dropped keyframe(s) {listed}; the route has {total} keyframes again"
        elif isinstance(edit, LandmarkAdded):
            store.remove_landmark(route, edit.index, edit.position, expect_revision=entry.revision)
        elif isinstance(edit, LandmarkRemoved):
            store.annotate(
                route,
                edit.index,
                edit.entry.get("type", ""),
                edit.entry.get("note", ""),
                expect_revision=entry.revision,
                position=edit.position,
            )
        else:
            store.rename_route(route, edit.old_name, expect_revision=entry.revision)
            route = edit.old_name
        if isinstance(edit, (LandmarkAdded, LandmarkRemoved)):
            index = edit.index
        return EditDone(route, store.revision_after_write, message, index)

    def _check_undo(self, entry: _UndoEntry, route: str, revision: str) -> None:
        """Refuse an undo from a page that does not show the route as the entry's edit left it."""
        kept = "the undo is kept"
        if route != entry.route:
            raise MapConflictError(
                f"cannot undo ({entry.message}): that edit is on route {entry.route!r}, not the "
                f"{route!r} this page shows; open {entry.route!r} to undo it ({kept})"
            )
        try:
            current = self.store.route_revision(route)
        except MapFileError as exc:  # renamed or deleted by another program
            raise MapConflictError(
                f"cannot undo ({entry.message}): route {route!r} was changed elsewhere since ({exc}); "
                f"{kept}, but it cannot apply until the route is back as that edit left it"
            ) from exc
        if revision != current:
            raise MapConflictError(
                f"cannot undo ({entry.message}): this page is out of date (the route was edited since "
                f"it was loaded); reload the page to see what undo would revert now ({kept})"
            )
        if entry.revision != current:
            raise MapConflictError(
                f"cannot undo ({entry.message}): route {route!r} was changed elsewhere since that edit "
                f"(by another page or the command line); {kept}, but it cannot apply until the route is "
                "back as that edit left it"
            )


def _listed(indices: list[int]) -> str:
    return ", ".join(str(i) for i in indices)
