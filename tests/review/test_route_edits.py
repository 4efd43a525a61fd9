"""The review page's edits as MapStore transactions: revisions, undo, conflicts, read-only."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from review_maps import BLURRED, FRAMES, ROUTE, teach_review_map

from guidenav.errors import MapConflictError, MapFileError
from guidenav.mapping import route_edits
from guidenav.mapping.store import MapStore
from guidenav.review.edits import EditSession
from guidenav.review.findings import review_route
from guidenav.types import KeyframePoints, Pose2D


@pytest.fixture
def review_map(tmp_path):
    return teach_review_map(tmp_path)


def _with_points(path):
    """Give every keyframe a pose and a few 3D points, so undo must bring those back too."""
    rng = np.random.default_rng(2)
    with MapStore(path) as store:
        count = len(store.keyframe_indices(ROUTE))
        poses = [Pose2D(0.5 * i, 0.0, 0.01 * i) for i in range(count)]
        points = [
            KeyframePoints(
                rng.normal(size=(5, 3)).astype(np.float32) + [0, 0, 5],
                rng.uniform(0, 90, size=(5, 2)).astype(np.float32),
                rng.normal(size=(5, 8)).astype(np.float32),
            )
            for _ in range(count)
        ]
        store.set_structure(ROUTE, "odometry", poses, points, encoding="float16")


def _snapshot(path):
    """Everything a keyframe holds that repeat reads, in index order."""
    with MapStore(path) as store:
        topo = store.load_route(ROUTE)
        jpegs = store.keyframe_jpegs(ROUTE)
        assert store.verify_route(ROUTE) == []
    return [
        (
            kf.index,
            kf.source_index,
            kf.distance_m,
            kf.quality,
            kf.odometry,
            kf.path_pose,
            None if kf.points is None else kf.points.xyz.tobytes(),
            kf.annotations,
            hashlib.sha1(jpeg).hexdigest(),
            kf.descriptor.tobytes(),
        )
        for kf, jpeg in zip(topo.keyframes, jpegs, strict=True)
    ]


def test_findings_flag_the_blurred_keyframe_only(review_map):
    with MapStore(review_map) as store:
        findings = review_route(store.load_route(ROUTE))
    assert [k.index for k in findings.suggestions] == [BLURRED]
    assert findings.suggestions[0].flags == ("blurred",)
    assert "that of its neighbours" in findings.suggestions[0].reasons[0]


def test_drop_and_undo_bring_back_every_stored_byte(review_map):
    _with_points(review_map)
    before = _snapshot(review_map)
    with MapStore(review_map) as store:
        session = EditSession(store)
        revision = store.route_revision(ROUTE)
        done = session.drop(ROUTE, [3, BLURRED, 4], revision)
        assert done.revision != revision
        assert done.message == "dropped keyframe(s) 3, 4, 9; 21 keyframes remain"
        assert len(store.keyframe_indices(ROUTE)) == FRAMES - 3
        assert store.verify_route(ROUTE) == []
        assert session.undo_label == done.message
        undone = session.undo(ROUTE, done.revision)
        assert undone.message == "undid: dropped keyframe(s) 3, 4, 9; the route has 24 keyframes again"
        assert undone.revision == revision and session.undo_label is None
    assert _snapshot(review_map) == before


def test_landmarks_and_rename_undo_in_reverse_order(review_map):
    with MapStore(review_map) as store:
        session = EditSession(store)
        rev = store.route_revision(ROUTE)
        rev = session.add_landmark(ROUTE, 2, "crossing", "zebra", rev).revision
        rev = session.add_landmark(ROUTE, 2, "curb", "", rev).revision
        rev = session.remove_landmark(ROUTE, 2, 0, rev).revision
        assert store.load_route(ROUTE).keyframes[2].annotations["landmarks"] == [{"type": "curb"}]
        done = session.rename(ROUTE, "corridor east", rev)
        assert done.route == "corridor east" and store.route_names() == ["corridor east"]
        done = session.undo(done.route, done.revision)  # the rename
        assert done.route == ROUTE
        done = session.undo(ROUTE, done.revision)  # the removal: the crossing is back in first place
        marks = store.load_route(ROUTE).keyframes[2].annotations["landmarks"]
        assert marks == [{"type": "crossing", "note": "zebra"}, {"type": "curb"}]
        done = session.undo(ROUTE, done.revision)
        session.undo(ROUTE, done.revision)
        assert store.load_route(ROUTE).keyframes[2].annotations == {}  # as taught, not an empty list
        with pytest.raises(MapConflictError, match="nothing to undo"):
            session.undo(ROUTE, store.route_revision(ROUTE))


def test_a_whole_session_of_mixed_edits_undoes_to_the_route_as_taught(review_map):
    _with_points(review_map)
    before = _snapshot(review_map)
    with MapStore(review_map) as store:
        session = EditSession(store)
        taught = store.route_revision(ROUTE)
        rev = session.drop(ROUTE, [3], taught).revision
        rev = session.add_landmark(ROUTE, 4, "door", "glass", rev).revision
        rev = session.drop(ROUTE, [5, 6, 7], rev).revision
        rev = session.rename(ROUTE, "east", rev).revision
        rev = session.add_landmark("east", 0, "curb", "", rev).revision
        done = session.drop("east", [0, FRAMES - 5], rev)
        assert len(store.keyframe_indices("east")) == FRAMES - 6
        landings = []
        while session.undo_label is not None:
            done = session.undo(done.route, done.revision)
            landings.append(done.index)
            assert 0 <= done.index < len(store.keyframe_indices(done.route))
        assert store.route_names() == [ROUTE] and store.route_revision(ROUTE) == taught
        assert landings == [0, 0, 0, 5, 4, 3]  # the keyframe each undo brought back
    assert _snapshot(review_map) == before


def test_a_cli_edit_guards_the_route_it_read(review_map, monkeypatch):
    """A command's checks and its write must see the same route: a page's drop landing between
    them is refused, not applied to keyframes renumbered under it."""
    with MapStore(review_map) as cli, MapStore(review_map) as page:
        read = route_edits.keyframe_indices

        def page_drops_first(conn, route):
            found = read(conn, route)
            if conn is cli.connection:  # the page's drop, between the command's read and write
                page.drop_keyframes(ROUTE, [0])
            return found

        monkeypatch.setattr(route_edits, "keyframe_indices", page_drops_first)
        with pytest.raises(MapConflictError, match="changed by someone else"):
            cli.drop_keyframes(ROUTE, [FRAMES - 1])
        assert len(page.keyframe_indices(ROUTE)) == FRAMES - 1


def test_an_edit_from_a_stale_view_changes_nothing(review_map):
    with MapStore(review_map) as page_a, MapStore(review_map) as page_b:
        seen = page_a.route_revision(ROUTE)
        assert seen == page_b.route_revision(ROUTE)
        EditSession(page_b).drop(ROUTE, [0], seen)  # page B drops keyframe 0 first
        before = _snapshot(review_map)
        session_a = EditSession(page_a)
        with pytest.raises(MapConflictError, match="changed by someone else"):
            session_a.drop(ROUTE, [5], seen)
        with pytest.raises(MapConflictError):
            session_a.add_landmark(ROUTE, 5, "door", "", seen)
        with pytest.raises(MapConflictError):
            session_a.rename(ROUTE, "other", seen)
        assert session_a.undo_label is None
    assert _snapshot(review_map) == before


def test_undo_is_refused_once_someone_else_changed_the_route(review_map):
    taught = _snapshot(review_map)
    with MapStore(review_map) as page, MapStore(review_map) as cli:
        session = EditSession(page)
        done = session.drop(ROUTE, [BLURRED], page.route_revision(ROUTE))
        with pytest.raises(MapConflictError, match="out of date.*the undo is kept"):
            session.undo(ROUTE, "0" * 16)  # a page that does not show the drop
        cli.annotate(ROUTE, 0, "door")  # the CLI, in between
        before = _snapshot(review_map)
        with pytest.raises(MapConflictError, match="changed elsewhere since that edit.*the undo is kept"):
            session.undo(ROUTE, page.route_revision(ROUTE))
        with pytest.raises(MapConflictError, match="out of date"):
            session.undo(ROUTE, done.revision)  # the page as the drop left it: stale now
        assert session.undo_label == done.message  # kept: undone once the route is back
        assert _snapshot(review_map) == before
        cli.remove_landmark(ROUTE, 0, 0)
        assert session.undo(ROUTE, done.revision).message.startswith("undid: dropped")
    assert _snapshot(review_map) == taught


def test_rename_refuses_a_taken_or_hidden_name(review_map):
    with MapStore(review_map) as store:
        with pytest.raises(MapFileError, match="must not start with '.staging/'"):
            store.rename_route(ROUTE, ".staging/x")
        with pytest.raises(MapFileError, match="must not be empty"):
            store.rename_route(ROUTE, " ")
        store.rename_route(ROUTE, ROUTE)  # its own name: a no-op, not a clash
    teach_review_map(review_map.parent, route="second")
    with MapStore(review_map) as store:
        with pytest.raises(MapFileError, match="already has a route 'second'"):
            store.rename_route(ROUTE, "second")
        assert store.route_names() == [ROUTE, "second"]


def test_read_only_store_refuses_every_edit(review_map):
    digest = hashlib.sha1(review_map.read_bytes()).hexdigest()
    with MapStore(review_map, read_only=True) as store:
        revision = store.route_revision(ROUTE)
        for edit in (
            lambda: store.drop_keyframes(ROUTE, [1], revision),
            lambda: store.annotate(ROUTE, 1, "curb"),
            lambda: store.rename_route(ROUTE, "x"),
        ):
            with pytest.raises(MapFileError, match="opened read-only"):
                edit()
    assert hashlib.sha1(review_map.read_bytes()).hexdigest() == digest
