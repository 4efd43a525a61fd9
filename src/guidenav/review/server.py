"""Serve the review app: check the map first, bind, print the URLs, open a browser, run uvicorn.

The map is opened and the route loaded before anything is bound, so that a damaged file or an
unknown route gets the CLI's one-line error and no server starts.

The Host header is checked wherever the page is served (review.http_guards says why): it must
name one of the addresses served on, or a name given with ``--allow-host``. On a wildcard
address (``0.0.0.0``, ``::``) those are this machine's interface addresses, and the URLs printed
are one per address, each one another machine (or this one) can use.
"""

from __future__ import annotations

import errno
import ipaddress
import os
import re
import socket
import sys
import webbrowser
from dataclasses import dataclass, field
from urllib.parse import quote

from guidenav.errors import GuideNavError
from guidenav.extras import require
from guidenav.mapping.store import MapStore
from guidenav.review.findings import ReviewConfig
from guidenav.review.http_guards import ServeLimits

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
# How Debian's chromium is started headless to look at the page (the browser test, the docs'
# screenshots): as root without a sandbox, and with nothing of its own reaching for the network.
HEADLESS_CHROMIUM_ARGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    "--no-first-run",
)


@dataclass(frozen=True)
class ReviewServerConfig:
    path: str
    route: str | None = None
    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT  # 0: any free port
    read_only: bool = False
    open_browser: bool = True
    review: ReviewConfig | None = None  # what the page flags (default: ReviewConfig())
    allow_hosts: tuple[str, ...] = ()  # more names the Host header may give (--allow-host)
    limits: ServeLimits = field(default_factory=ServeLimits)


def _is_address(host: str) -> bool:
    try:
        ipaddress.ip_address(host.split("%")[0])
    except ValueError:
        return False
    return True


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_map(config: ReviewServerConfig) -> None:
    """Open the file and load the route as every map command does; raise their errors."""
    with MapStore(config.path, read_only=config.read_only) as store:
        if config.route is not None:
            store.load_route(config.route)


def bind(host: str, port: int) -> socket.socket:
    if not 0 <= port <= 65535:
        raise GuideNavError(f"map review: --port must be between 0 and 65535, got {port}")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    # Named TCP, so that asyncio turns Nagle off on each connection: otherwise every answer on a
    # kept-alive connection (a browser's) waits 40 ms for the client's delayed ACK.
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if family == socket.AF_INET6 and _unspecified(host):
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 0)  # "::" serves IPv4 too
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise GuideNavError(f"map review: port {port} is in use; pick another with --port") from exc
        reason = exc.strerror or str(exc)
        raise GuideNavError(f"map review: cannot serve on {host}:{port}: {reason}") from exc
    return sock


def served_addresses(sock: socket.socket) -> list[str]:
    """The addresses a client can reach the bound socket at, loopback first: on ``0.0.0.0`` each
    IPv4 address of this machine's interfaces, on ``::`` each of its addresses (an IPv6 link-local
    one needs its interface named in a URL, so it is left out), otherwise the one bound."""
    bound = sock.getsockname()[0]
    if not _unspecified(bound):
        return [bound]
    import psutil

    families = (socket.AF_INET, socket.AF_INET6) if sock.family == socket.AF_INET6 else (socket.AF_INET,)
    found = {
        a.address
        for addresses in psutil.net_if_addrs().values()
        for a in addresses
        if a.family in families and "%" not in a.address
    }
    return sorted(found, key=lambda a: (not ipaddress.ip_address(a).is_loopback, ":" in a, a))


def _unspecified(address: str) -> bool:
    """True for a wildcard address (``0.0.0.0``, ``::``): every interface of this machine."""
    try:
        return ipaddress.ip_address(address.split("%")[0]).is_unspecified
    except ValueError:
        return False


def _as_host(address: str) -> str:
    """An address as a Host header or URL writes it ("::1" -> "[::1]")."""
    return f"[{address}]" if ":" in address else address


def page_urls(sock: socket.socket, route: str | None) -> list[str]:
    """One URL of the page per address served on."""
    port = sock.getsockname()[1]
    path = f"route?name={quote(route)}" if route is not None else ""
    return [f"http://{_as_host(address)}:{port}/{path}" for address in served_addresses(sock)]


_HOST_NAME = re.compile(r"[a-z0-9]([a-z0-9-]*[a-z0-9])?(\.[a-z0-9]([a-z0-9-]*[a-z0-9])?)*\.?", re.ASCII)


def allow_host_name(name: str) -> str:
    """An ``--allow-host`` name as the Host check compares it: a DNS name or an IP address,
    without port or wildcard; anything else is a one-line error."""
    name = name.strip().lower()
    try:
        return _as_host(str(ipaddress.ip_address(name.strip("[]"))))
    except ValueError:
        pass
    if not _HOST_NAME.fullmatch(name) or len(name) > 253:
        raise GuideNavError(
            f"map review: --allow-host takes a host name or IP address without a port, got {name!r}"
        )
    return name


def allowed_hosts(sock: socket.socket, extra: tuple[str, ...] = ()) -> list[str]:
    """The names the Host header may give: every address served on, "localhost" where a
    loopback address is one of them, and the ``--allow-host`` names."""
    addresses = served_addresses(sock)
    names = {_as_host(a) for a in addresses} | {allow_host_name(n) for n in extra}
    if any(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in addresses):
        names.add("localhost")
    return sorted(names)


def _has_browser_display() -> bool:
    """Only where a browser can show a window: on a headless robot computer, print the URL only."""
    display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    return sys.platform in ("darwin", "win32") or bool(display)


def serve(config: ReviewServerConfig) -> None:
    require("review")
    import uvicorn

    from guidenav.review.app import create_app

    check_map(config)
    # the names the Host header may give besides the addresses: checked before anything is bound
    names = (*config.allow_hosts, *(() if _is_address(config.host) else (config.host,)))
    for name in names:
        allow_host_name(name)
    if not is_loopback(config.host):
        print(
            f"warning: serving on {config.host}, not this computer only: anyone on the network who can reach "
            "it can see the map and, unless --read-only, edit it",
            file=sys.stderr,
        )
    sock = bind(config.host, config.port)
    allowed = allowed_hosts(sock, names)
    app = create_app(
        config.path,
        read_only=config.read_only,
        allowed_hosts=allowed,
        config=config.review,
        limits=config.limits,
    )
    urls = page_urls(sock, config.route)
    mode = " (read-only)" if config.read_only else ""
    print(f"reviewing {config.path}{mode} at {' or '.join(urls)}  (Ctrl+C to stop)", flush=True)
    if config.open_browser and _has_browser_display():
        webbrowser.open(urls[0])
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", access_log=False, lifespan="on"))
    try:
        server.run(sockets=[sock])
    finally:
        sock.close()
