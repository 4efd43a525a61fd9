"""``guidenav map review`` started as a user starts it, in its own process, on a free port."""

from __future__ import annotations

import contextlib
import json
import re
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

GUIDENAV = str(Path(sys.executable).with_name("guidenav"))


@contextlib.contextmanager
def review_server(path: Path, *args: str):
    """Yields the URL printed by ``map review FILE --port 0 --no-browser ARGS``; stops it after."""
    with review_process(path, *args) as (url, _):
        yield url


@contextlib.contextmanager
def review_process(path: Path, *args: str):
    """Yields the first URL printed and the server's process (to measure its memory)."""
    process = subprocess.Popen(
        [GUIDENAV, "map", "review", str(path), "--port", "0", "--no-browser", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = process.stdout.readline()  # printed once the socket is bound
        found = re.search(r"http://\S+", line)
        stderr = process.stderr.read() if process.poll() is not None else ""
        assert found, f"no URL printed: {line!r} {stderr}"
        url = found.group(0)
        _wait_ready(base_of(url))
        yield url, process
    finally:
        process.terminate()
        process.wait(timeout=20)


def _wait_ready(base: str) -> None:
    deadline = time.monotonic() + 30
    while True:
        try:
            urllib.request.urlopen(base + "/", timeout=5).read()
            return
        except (urllib.error.URLError, ConnectionError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def base_of(url: str) -> str:
    return url[: url.index("/", len("http://"))]


def get(url: str, headers: dict[str, str] | None = None) -> tuple[int, bytes]:
    request = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            return response.status, response.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read()


def post(base: str, action: str, body: object, token: str | None) -> tuple[int, dict]:
    data = body if isinstance(body, bytes) else json.dumps(body).encode()
    headers = {"Content-Type": "application/json", **({"X-GuideNav-Token": token} if token else {})}
    request = urllib.request.Request(f"{base}/edit/{action}", data=data, headers=headers, method="POST")
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            return response.status, json.loads(response.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def page_state(base: str, route: str) -> tuple[str, str]:
    """The session token and the route revision that the route page carries."""
    status, html = get(f"{base}/route?name={urllib.request.quote(route)}")
    assert status == 200
    text = html.decode()
    token = re.search(r'name="guidenav-token" content="([^"]+)"', text).group(1)
    revision = re.search(r'data-revision="([^"]+)"', text).group(1)
    return token, revision


def ready_findings(base: str, route: str) -> dict:
    """``GET /findings`` asked until the route is measured (the page asks every 0.5 s)."""
    deadline = time.monotonic() + 30
    while True:
        status, body = get(f"{base}/findings?name={urllib.request.quote(route)}")
        assert status == 200, body
        found = json.loads(body)
        if found["ready"] or time.monotonic() > deadline:
            return found
        time.sleep(0.05)
