"""What stands before every handler of the review server: plain ASGI wrappers, so that each rule
holds for every response and every request, Starlette's own 404/405 and 500 included.

- ``SecurityHeaders``: every response says that no other site may embed it (CORP), frame it
  or run anything in it (CSP), that its type is not to be guessed, and sends no Referer.
  Without ``Cross-Origin-Resource-Policy`` any page the trainer opens could draw the map's
  keyframes with ``<img>`` (and read their pixels' sizes);
- ``HostCheck``: the Host header must name an address the server was asked to serve on, or a
  name given with ``--allow-host``, so that a DNS-rebinding page (an attacker's name pointed at
  this machine) cannot read the page, and with it the session token;
- ``BodyLimit``: no request body grows past ``ServeLimits.max_body_bytes``, with or without a
  token: one announced longer is refused at once, one sent in chunks is counted as it comes and
  cut off at the limit. The edits are a few hundred bytes of JSON; without a limit, one
  request of 300 MB held over a gigabyte of the server's memory.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from guidenav.config import check_ranges, setting

CONTENT_SECURITY_POLICY = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self'; "
    "connect-src 'self'; form-action 'none'; frame-ancestors 'none'"
)
SECURITY_HEADERS = {
    "content-security-policy": CONTENT_SECURITY_POLICY,
    "cross-origin-resource-policy": "same-origin",
    "x-content-type-options": "nosniff",
    "referrer-policy": "no-referrer",
}
_RAW_HEADERS = [(name.encode(), value.encode()) for name, value in SECURITY_HEADERS.items()]


@dataclass(frozen=True)
class ServeLimits:
    # bytes a request body may hold (an edit is JSON of a few hundred bytes)
    max_body_bytes: int = setting(64 * 1024, ge=1024, le=16 * 1024 * 1024)

    def __post_init__(self) -> None:
        check_ranges(self, "server")


async def _refuse(send: Any, status: int, message: str) -> None:
    """A one-line JSON error, and the connection closed (a body may still be on its way)."""
    body = json.dumps({"error": message}).encode()
    headers = [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(body)).encode()),
        (b"connection", b"close"),
    ]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


class SecurityHeaders:
    """Adds ``SECURITY_HEADERS`` to every HTTP response of ``app`` (replacing any of the same name)."""

    def __init__(self, app: Any) -> None:
        self.app = app

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def secured(message: dict) -> None:
            if message["type"] == "http.response.start":
                headers = message.get("headers", [])
                kept = [(k, v) for k, v in headers if k.lower().decode() not in SECURITY_HEADERS]
                message = {**message, "headers": kept + _RAW_HEADERS}
            await send(message)

        await self.app(scope, receive, secured)


def host_name(header: str) -> str:
    """The name in a Host header, without its port, lower case ("[::1]:8765" -> "[::1]")."""
    header = header.strip().lower()
    if header.startswith("["):
        end = header.find("]")
        return header[: end + 1] if end > 0 else header
    return header.rsplit(":", 1)[0] if header.count(":") == 1 else header


class HostCheck:
    """Refuses (400) a request whose Host header names none of ``allowed`` (names as a Host header
    writes them: ``127.0.0.1``, ``[::1]``, ``robot.local``)."""

    def __init__(self, app: Any, allowed: list[str]) -> None:
        self.app = app
        self.allowed = frozenset(name.lower() for name in allowed)

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        header = dict(scope["headers"]).get(b"host", b"").decode("latin-1")
        if host_name(header) not in self.allowed:
            names = ", ".join(sorted(self.allowed))
            await _refuse(
                send,
                400,
                f"this server answers to {names} only, not to the Host {header[:80]!r}; "
                "add a name it may be reached by with --allow-host NAME",
            )
            return
        await self.app(scope, receive, send)


class BodyLimit:
    """Reads each request's body before ``app`` does, refusing (413) one over ``limit`` bytes: one
    announced longer before a byte of it is read, one sent in chunks once the limit is passed.
    What ``app`` then reads is the body kept (at most ``limit`` bytes)."""

    def __init__(self, app: Any, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        too_large = (
            f"the request body is over this server's limit of {self.limit} bytes (server.max_body_bytes)"
        )
        declared = dict(scope["headers"]).get(b"content-length", b"")
        if declared.isdigit() and int(declared) > self.limit:
            await _refuse(send, 413, too_large)
            return
        body = bytearray()
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return  # the client went away: nobody to answer
            body += message.get("body", b"")
            if len(body) > self.limit:
                await _refuse(send, 413, too_large)
                return
            if not message.get("more_body", False):
                break
        first: dict | None = {"type": "http.request", "body": bytes(body), "more_body": False}

        async def replay() -> dict:
            nonlocal first
            if first is None:
                return await receive()  # after the body: the disconnect, when it comes
            message, first = first, None
            return message

        await self.app(scope, replay, send)
