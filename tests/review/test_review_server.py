"""The review server's rules, over real HTTP to ``guidenav map review`` in its own process."""

from __future__ import annotations

import hashlib
import socket
import subprocess
import threading

import pytest
from review_maps import BLURRED, FRAMES, ROUTE, teach_review_map
from review_server import GUIDENAV, base_of, get, page_state, post, ready_findings, review_server

from guidenav.mapping.store import MapStore


@pytest.fixture
def review_map(tmp_path):
    return teach_review_map(tmp_path)


def _digest(path) -> str:
    return hashlib.sha1(path.read_bytes()).hexdigest()


def test_pages_images_and_refusals(review_map):
    digest = _digest(review_map)
    with review_server(review_map, "--route", ROUTE) as url:
        base = base_of(url)
        assert url == f"{base}/route?name={ROUTE}"
        status, html = get(url)
        text = html.decode()
        assert status == 200 and "Looking for keyframes worth a look" in text  # measured apart
        found = ready_findings(base, ROUTE)
        assert [(s["index"], s["flags"]) for s in found["suggestions"]] == [(BLURRED, ["blurred"])]
        status, listing = get(base + "/")
        assert status == 200 and f"{FRAMES}</td>" in listing.decode()
        status, jpeg = get(f"{base}/image?name={ROUTE}&kf=3")
        with MapStore(review_map) as store:
            assert status == 200 and jpeg == store.keyframe_jpeg(ROUTE, 3)  # the stored JPEG as it is
        status, thumb = get(f"{base}/thumb?name={ROUTE}&kf=3")
        assert status == 200 and thumb[:2] == b"\xff\xd8"
        token, revision = page_state(base, ROUTE)

        # no path from a request reaches the disk: only the opened map and the fixed static files
        for path in (
            "/static/../../setup.py",
            "/static/%2e%2e%2fpyproject.toml",
            "/static/review.py",
            "/image?name=..%2F..%2Fetc%2Fpasswd&kf=0",
            f"/image?name={ROUTE}&kf=-1",
            f"/image?name={ROUTE}&kf={FRAMES}",
            f"/thumb?name={ROUTE}&kf=x",
            f"/keyframe?name={ROUTE}&kf=--1",
            f"/keyframe?name={ROUTE}&kf=%C2%B2",
            f"/route?name={ROUTE}&kf={FRAMES}",
            "/route?name=nowhere",
            "/etc/passwd",
        ):
            status, _ = get(base + path)
            assert 400 <= status < 500, path
        # a Host header that is not ours (a DNS-rebinding page) is refused
        status, _ = get(base + "/", headers={"Host": "attacker.example:80"})
        assert status == 400

        drop = {"route": ROUTE, "revision": revision, "indices": [BLURRED]}
        assert post(base, "drop", drop, None)[0] == 403
        assert post(base, "drop", drop, token + "x")[0] == 403
        assert post(base, "drop", {**drop, "indices": [FRAMES]}, token)[0] == 404
        assert post(base, "drop", {**drop, "indices": [True]}, token)[0] == 404
        assert post(base, "drop", {**drop, "indices": ["--1"]}, token)[0] == 404
        assert post(base, "mark", {**drop, "index": "\u00b2", "landmark": "curb"}, token)[0] == 404
        assert post(base, "unmark", {**drop, "index": 2, "position": True}, token)[0] == 404
        assert post(base, "drop", b"[" * 60000, token)[0] == 400  # nested past Python's recursion
        assert post(base, "drop", b"[" * 100000, token)[0] == 413  # over the body size limit
        assert post(base, "drop", {**drop, "route": "nowhere"}, token)[0] == 404
        assert post(base, "drop", {**drop, "indices": list(range(FRAMES))}, token)[0] == 400
        assert post(base, "drop", {**drop, "revision": None}, token)[0] == 400
        assert post(base, "drop", b"{not json", token)[0] == 400
        assert post(base, "mark", {**drop, "index": 2, "landmark": "bench"}, token)[0] == 400
        assert post(base, "unmark", {**drop, "index": 2, "position": 0}, token)[0] == 404
        assert post(base, "rename", {**drop, "new_name": ""}, token)[0] == 400
        status, answer = post(base, "drop", {**drop, "revision": "0" * 16}, token)
        assert status == 409 and "reload it" in answer["error"]
        status, answer = post(base, "undo", {"route": ROUTE, "revision": revision}, token)
        assert status == 409 and answer["error"] == "nothing to undo in this session"
        assert post(base, "undo", {}, token)[0] == 400  # an undo names the page's route and revision
        assert _digest(review_map) == digest  # nothing above changed the file

        status, answer = post(base, "drop", drop, token)
        assert status == 200 and answer["message"].startswith(f"dropped keyframe(s) {BLURRED};")
    with MapStore(review_map) as store:
        assert len(store.keyframe_indices(ROUTE)) == FRAMES - 1


def test_read_only_refuses_edits(review_map):
    digest = _digest(review_map)
    with review_server(review_map, "--read-only") as url:
        base = base_of(url)
        token, revision = page_state(base, ROUTE)
        status, html = get(f"{base}/route?name={ROUTE}")
        assert status == 200 and "read-only" in html.decode() and 'id="drop"' not in html.decode()
        for action, body in (
            ("drop", {"indices": [1]}),
            ("mark", {"index": 1, "landmark": "curb"}),
            ("rename", {"new_name": "x"}),
        ):
            status, answer = post(base, action, {"route": ROUTE, "revision": revision, **body}, token)
            assert status == 403 and "read-only" in answer["error"]
    assert _digest(review_map) == digest


def test_two_servers_editing_at_once_leave_a_consistent_file(review_map):
    """Two pages on two servers, plus the CLI, edit one route at the same moment: every edit
    either lands whole or is refused with 409, and the file stays sound."""
    with review_server(review_map) as url_a, review_server(review_map) as url_b:
        pages = [base_of(url_a), base_of(url_b)]
        answers: list[tuple[int, dict]] = []
        barrier = threading.Barrier(4)

        def drop_first(base: str, token: str, revision: str) -> None:
            barrier.wait()
            answers.append(post(base, "drop", {"route": ROUTE, "revision": revision, "indices": [0]}, token))

        threads = []
        for base in pages:
            token, revision = page_state(base, ROUTE)
            threads += [threading.Thread(target=drop_first, args=(base, token, revision)) for _ in range(2)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(timeout=60)
        statuses = sorted(status for status, _ in answers)
        assert statuses == [200, 409, 409, 409], answers

        # then both pages and the CLI keep editing with fresh views, interleaved
        for step in range(4):
            base = pages[step % 2]
            token, revision = page_state(base, ROUTE)
            body = {"route": ROUTE, "revision": revision, "index": step, "landmark": "curb"}
            assert post(base, "mark", body, token)[0] == 200
            cli = subprocess.run(
                [GUIDENAV, "map", "annotate", str(review_map), ROUTE, str(step), "--landmark", "door"],
                capture_output=True,
                text=True,
            )
            assert cli.returncode == 0, cli.stderr
        stale = post(base, "mark", {**body, "index": 9}, token)  # the CLI edited since that view
        assert stale[0] == 409
    with MapStore(review_map) as store:
        assert store.verify_route(ROUTE) == []
        topo = store.load_route(ROUTE)
    assert len(topo) == FRAMES - 1 and topo.keyframes[0].source_index == 1
    marks = [[m["type"] for m in kf.annotations.get("landmarks", [])] for kf in topo.keyframes[:5]]
    assert marks == [["curb", "door"]] * 4 + [[]]


def _review(*args: str) -> subprocess.CompletedProcess:
    command = [GUIDENAV, "map", "review", *args, "--no-browser"]
    return subprocess.run(command, capture_output=True, text=True, timeout=60)


def test_a_bad_map_or_route_is_one_line_before_any_server(review_map, tmp_path):
    damaged = tmp_path / "damaged.gnav"
    damaged.write_bytes(b"SQLite format 3\x00" + b"\x00" * 200)
    for args in ((str(damaged),), (str(review_map), "--route", "nowhere"), (str(tmp_path / "absent.gnav"),)):
        result = _review(*args, "--port", "0")
        assert result.returncode == 2 and result.stdout == "", result
        assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr
    info = subprocess.run(
        [GUIDENAV, "map", "info", str(review_map), "nowhere"], capture_output=True, text=True, timeout=60
    )
    assert _review(str(review_map), "--route", "nowhere").stderr == info.stderr  # the CLI's own words

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        result = _review(str(review_map), "--port", str(taken.getsockname()[1]))
    assert result.returncode == 2 and "is in use" in result.stderr and "Traceback" not in result.stderr


def _landmarks(path, index: int) -> list[str]:
    with MapStore(path) as store:
        return [m["type"] for m in store.load_route(ROUTE).keyframes[index].annotations.get("landmarks", [])]


def test_undo_from_a_stale_tab_is_refused_and_keeps_its_entry(review_map):
    """The issue's two tabs: A drops keyframe 5, B reloads, A marks a door, B's undo (on the
    revision it shows) must not take the door away; fresh undos then revert both, in order."""
    with review_server(review_map, "--route", ROUTE) as url:
        base = base_of(url)
        token, taught = page_state(base, ROUTE)
        dropped = post(base, "drop", {"route": ROUTE, "revision": taught, "indices": [5]}, token)[1]
        _, tab_b = page_state(base, ROUTE)  # tab B reloads: its button reads "Undo: dropped ... 5"
        assert tab_b == dropped["revision"]
        door = {"route": ROUTE, "revision": tab_b, "index": 2, "landmark": "door"}
        assert post(base, "mark", door, token)[0] == 200  # tab A

        status, answer = post(base, "undo", {"route": ROUTE, "revision": tab_b}, token)
        assert status == 409 and "out of date" in answer["error"] and "reload" in answer["error"]
        assert "kept" in answer["error"]
        assert _landmarks(review_map, 2) == ["door"]

        _, fresh = page_state(base, ROUTE)
        status, answer = post(base, "undo", {"route": ROUTE, "revision": fresh}, token)
        assert status == 200 and answer["message"] == "undid: marked a door on keyframe 2"
        assert _landmarks(review_map, 2) == []
        _, fresh = page_state(base, ROUTE)
        status, answer = post(base, "undo", {"route": ROUTE, "revision": fresh}, token)
        assert status == 200 and answer["index"] == 5 and answer["revision"] == taught
        assert (
            f"{FRAMES} keyframes" in answer["message"] and f"{FRAMES - 1} keyframes" not in answer["message"]
        )
    with MapStore(review_map) as store:
        assert len(store.keyframe_indices(ROUTE)) == FRAMES


def test_an_edit_from_another_process_reaches_the_running_page(review_map):
    """The server keeps the route's revision between requests; a CLI edit (another connection)
    must still show on the next page, refuse edits and undos made before it, and keep the undo."""
    with review_server(review_map, "--route", ROUTE) as url:
        base = base_of(url)
        token, taught = page_state(base, ROUTE)
        for kf in (0, 3, FRAMES - 1):  # the revision is read by image and keyframe requests too
            assert get(f"{base}/thumb?name={ROUTE}&kf={kf}")[0] == 200
        dropped = post(base, "drop", {"route": ROUTE, "revision": taught, "indices": [BLURRED]}, token)[1]
        assert page_state(base, ROUTE)[1] == dropped["revision"]  # the page reloads: the server reads it
        cli = subprocess.run(
            [GUIDENAV, "map", "drop", str(review_map), ROUTE, "0"], capture_output=True, text=True, timeout=60
        )
        assert cli.returncode == 0, cli.stderr
        _, seen = page_state(base, ROUTE)
        assert seen != dropped["revision"]
        assert f'data-count="{FRAMES - 2}"' in get(f"{base}/route?name={ROUTE}")[1].decode()
        assert get(f"{base}/thumb?name={ROUTE}&kf={FRAMES - 2}")[0] == 404  # the last one moved up

        stale = {"route": ROUTE, "revision": dropped["revision"], "index": 1, "landmark": "curb"}
        assert post(base, "mark", stale, token)[0] == 409
        status, answer = post(base, "undo", {"route": ROUTE, "revision": seen}, token)
        assert status == 409 and "changed elsewhere" in answer["error"] and "kept" in answer["error"]
        status, html = get(f"{base}/route?name={ROUTE}")
        assert "Undo: dropped keyframe(s)" in html.decode()  # the entry is still there
        assert post(base, "mark", {**stale, "revision": seen}, token)[0] == 200
