"""The review server closed to other sites, probed as an attacker would, over real HTTP to
``guidenav map review`` in its own process: headers on every response, the body size limit,
the Host check off loopback, route names, and (in Debian's Chromium) an ``<img>`` embedded
by another origin."""

from __future__ import annotations

import contextlib
import http.client
import http.server
import os
import shutil
import socket
import threading
import urllib.parse

import psutil
import pytest
from review_maps import ROUTE, teach_review_map
from review_server import base_of, get, page_state, post, review_process, review_server

from guidenav.cli import main
from guidenav.errors import GuideNavError
from guidenav.mapping.route_names import MAX_ROUTE_NAME
from guidenav.mapping.store import MapStore
from guidenav.review.http_guards import ServeLimits, host_name
from guidenav.review.server import HEADLESS_CHROMIUM_ARGS, allow_host_name, bind, page_urls

CLOSED_HEADERS = {
    "cross-origin-resource-policy": "same-origin",
    "x-content-type-options": "nosniff",
    "referrer-policy": "no-referrer",
}


@pytest.fixture
def review_map(tmp_path):
    return teach_review_map(tmp_path)


def _request(base: str, method: str, path: str, headers: dict | None = None, body: bytes | None = None):
    parsed = urllib.parse.urlsplit(base)
    connection = http.client.HTTPConnection(parsed.hostname, parsed.port, timeout=30)
    try:
        connection.request(method, path, body=body, headers=headers or {})
        response = connection.getresponse()
        return response.status, {k.lower(): v for k, v in response.getheaders()}, response.read()
    finally:
        connection.close()


def test_every_response_is_closed_to_other_sites(review_map):
    with review_server(review_map) as url:
        base = base_of(url)
        token, revision = page_state(base, ROUTE)
        probes = [
            ("GET", "/", None, 200),
            ("GET", f"/route?name={ROUTE}", None, 200),
            ("GET", f"/thumb?name={ROUTE}&kf=1", None, 200),
            ("GET", "/static/review.css", None, 200),
            ("GET", "/no/such/page", None, 404),  # Starlette's own 404
            ("GET", "/edit/drop", None, 405),  # and its 405
            ("GET", f"/image?name={ROUTE}&kf=99999", None, 404),
            ("POST", "/edit/drop", b"{}", 403),  # no token
            ("POST", "/edit/drop", b"x" * (ServeLimits().max_body_bytes + 1), 413),
        ]
        for method, path, body, expected in probes:
            status, headers, _ = _request(base, method, path, body=body)
            assert status == expected, (method, path, status)
            for name, value in CLOSED_HEADERS.items():
                assert headers.get(name) == value, (path, name, headers)
            assert "default-src 'none'" in headers.get("content-security-policy", ""), path
        status, headers, _ = _request(base, "GET", "/", headers={"Host": "attacker.example"})
        assert status == 400 and headers.get("cross-origin-resource-policy") == "same-origin"
        # an edit within the limit still works
        body = {"route": ROUTE, "revision": revision, "index": 1, "landmark": "door"}
        assert post(base, "mark", body, token)[0] == 200


def _chunks(total: int, size: int = 1 << 20):
    """``total`` bytes in pieces of ``size``, made as they are sent (never all in memory)."""
    piece = b"[" * size
    for _ in range(total // size):
        yield piece


def _send_chunked(base: str, headers: dict, total: int) -> int | None:
    """POST ``total`` bytes chunked; the status the server answered, or None if it only hung up."""
    parsed = urllib.parse.urlsplit(base)
    connection = http.client.HTTPConnection(parsed.hostname, parsed.port, timeout=60)
    try:
        # cut off at the limit: the answer may still be there to read
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):
            connection.request("POST", "/edit/drop", _chunks(total), headers, encode_chunked=True)
        try:
            return connection.getresponse().status
        except (ConnectionError, http.client.HTTPException):
            return None
    finally:
        connection.close()


def test_a_300_mb_body_is_refused_and_the_server_memory_stays_bounded(review_map):
    with review_process(review_map) as (url, process):
        base = base_of(url)
        token, _ = page_state(base, ROUTE)
        server = psutil.Process(process.pid)
        before = server.memory_info().rss
        headers = {"Content-Type": "application/json", "X-GuideNav-Token": token}
        # announced: refused at once, before any of it is read
        status, _, _ = _request(base, "POST", "/edit/drop", {**headers, "Content-Length": str(300 << 20)})
        assert status == 413
        # not announced (chunked), with the token and without: counted as it comes, cut off
        for sent in (headers, {"Content-Type": "application/json"}):
            assert _send_chunked(base, sent, 300 << 20) in (413, None)
        grown = server.memory_info().rss - before
        assert grown < 100 << 20, f"the server grew by {grown / 2**20:.0f} MB"
        assert get(base + "/")[0] == 200  # and it still serves


def _interface_addresses() -> list[str]:
    return [
        a.address
        for addresses in psutil.net_if_addrs().values()
        for a in addresses
        if a.family == socket.AF_INET
    ]


def test_off_loopback_the_host_must_name_an_address_asked_for(review_map):
    with review_process(review_map, "--host", "0.0.0.0", "--allow-host", "robot.local") as (url, process):
        assert "0.0.0.0" not in url
        port = urllib.parse.urlsplit(url).port
        for host, expected in (
            ("evil.example", 400),
            (f"evil.example:{port}", 400),
            ("127.0.0.1.evil.example", 400),
            (f"robot.local:{port}", 200),
            (f"127.0.0.1:{port}", 200),
            *((f"{address}:{port}", 200) for address in _interface_addresses()),
        ):
            status, _, _ = _request(f"http://127.0.0.1:{port}", "GET", "/", headers={"Host": host})
            assert status == expected, host


def test_the_printed_urls_are_usable_ones():
    """One URL per address served on, never http://0.0.0.0:PORT/ (run without a map server:
    the URLs come from the bound socket alone)."""
    sock = bind("0.0.0.0", 0)
    try:
        port = sock.getsockname()[1]
        urls = page_urls(sock, ROUTE)
    finally:
        sock.close()
    assert urls[0] == f"http://127.0.0.1:{port}/route?name={ROUTE}"
    assert {urllib.parse.urlsplit(u).hostname for u in urls} == set(_interface_addresses())
    assert not any("0.0.0.0" in u for u in urls)


def test_route_names_are_one_printable_line_of_bounded_length(review_map, tmp_path, capsys):
    bad_names = ["two\nlines", "tab\there", "bell\x07", "x" * (MAX_ROUTE_NAME + 1), " padded", ".staging/x"]
    for name in bad_names:  # the CLI as a user runs it, in this process
        assert main(["map", "rename", str(review_map), ROUTE, name]) == 2
        assert main(["teach", "dir:/nowhere", "--out", str(tmp_path / "new.gnav"), "--route", name]) == 2
        errors = capsys.readouterr().err.strip().splitlines()
        assert len(errors) == 2 and all("route name" in line for line in errors), (name, errors)
    assert not (tmp_path / "new.gnav").exists()
    with review_server(review_map) as url:
        base = base_of(url)
        token, revision = page_state(base, ROUTE)
        for name in bad_names:
            status, answer = post(
                base, "rename", {"route": ROUTE, "revision": revision, "new_name": name}, token
            )
            assert status == 400 and "route name" in answer["error"] and "\n" not in answer["error"], name
        longest = "é" * MAX_ROUTE_NAME  # printable, not ASCII, and just at the limit
        status, answer = post(
            base, "rename", {"route": ROUTE, "revision": revision, "new_name": longest}, token
        )
        assert status == 200, answer
    with MapStore(review_map) as store:
        assert store.route_names() == [longest]
        store.rename_route(longest, ROUTE)
    assert main(["map", "ls", str(review_map)]) == 0 and ROUTE in capsys.readouterr().out


CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


class _OtherSite(http.server.BaseHTTPRequestHandler):
    """Another origin: a page that embeds the review server's thumbnail."""

    page = b""

    def do_GET(self):  # noqa: N802 (http.server's name)
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.end_headers()
        self.wfile.write(self.page)

    def log_message(self, *args) -> None:
        pass


def test_an_img_from_another_origin_is_blocked(review_map):
    playwright = pytest.importorskip("playwright.sync_api", reason="playwright is installed by make install")
    if not os.access(CHROMIUM, os.X_OK):
        pytest.skip("Debian's chromium comes with make install (install_system.sh)")
    with review_server(review_map) as url:
        thumb = f"{base_of(url)}/thumb?name={ROUTE}&kf=2"
        _OtherSite.page = f'<html><body><img id="probe" src="{thumb}"></body></html>'.encode()
        other = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _OtherSite)  # another port: another origin
        threading.Thread(target=other.serve_forever, daemon=True).start()
        try:
            with playwright.sync_playwright() as driver:
                browser = driver.chromium.launch(executable_path=CHROMIUM, args=list(HEADLESS_CHROMIUM_ARGS))
                page = browser.new_page()
                page.goto(f"http://127.0.0.1:{other.server_address[1]}/")
                page.wait_for_function("document.getElementById('probe').complete")
                assert page.evaluate("document.getElementById('probe').naturalWidth") == 0  # CORP
                page.goto(url)  # the same image, asked for by the review page's own origin, loads
                width = page.evaluate(
                    "src => new Promise(done => { const i = new Image();"
                    " i.onload = i.onerror = () => done(i.naturalWidth); i.src = src; })",
                    thumb,
                )
                assert width > 0
                browser.close()
        finally:
            other.shutdown()
            other.server_close()


def test_help_shows_the_new_options_with_their_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["map", "review", "--help"])
    shown = " ".join(capsys.readouterr().out.split())
    assert "--allow-host NAME" in shown and "repeatable" in shown
    assert f"server.*: max_body_bytes={ServeLimits().max_body_bytes}" in shown
    assert "(default: 127.0.0.1)" in shown


def test_host_headers_are_read_without_their_port():
    for header, name in (
        ("127.0.0.1:8765", "127.0.0.1"),
        ("[::1]:8765", "[::1]"),
        ("[::1]", "[::1]"),
        ("Robot.Local", "robot.local"),
        ("evil.example:80", "evil.example"),
        ("::1", "::1"),  # not a Host header's way: matches no allowed name
        ("", ""),
    ):
        assert host_name(header) == name, header
    assert allow_host_name("Robot.Local") == "robot.local" and allow_host_name("::1") == "[::1]"
    for bad in ("evil:80", "*.example", "a b", "http://x", ""):
        with pytest.raises(GuideNavError, match="--allow-host"):
            allow_host_name(bad)
