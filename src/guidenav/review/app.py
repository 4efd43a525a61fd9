"""``guidenav map review``: a local web page to see, clean and annotate the routes of a map file.

A Starlette app with server-rendered Jinja templates and one small plain-JavaScript file, all
inside the package: the page fetches nothing from the internet. What it serves comes from the
one map file it was opened on, through ``MapStore``; no part of a request is ever used as a
path, so nothing else on the disk can be reached.

Why each safety rule (the ones that hold for every request, whatever its path, are in
review.http_guards: the headers that close every response to other sites, the Host check and
the body size limit):
- edits are POSTs that carry the session's random token in a header. Another web page open in
  the same browser can send a POST to localhost, but cannot read ours to learn the token;
- every edit, undo included, names the route and revision the page showed, so two pages (or
  the page and the CLI) editing one route cannot apply an edit to a keyframe that has moved,
  nor undo another edit than the one the page's button names (see review.edits).

All handlers are ``async`` and run on the server's one event loop, so the one SQLite
connection is never used from two threads; an edit takes milliseconds. The route view is read
from the route's rows alone; the findings, which decode every image, are measured by
review.measuring's thread, on its own connection, and the page asks for them (``/findings``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import math
import re
import secrets
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

import cv2
import numpy as np
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse, Response
from starlette.routing import Route
from starlette.templating import Jinja2Templates

from guidenav.errors import GuideNavError, MapConflictError
from guidenav.mapping.map_schema import LANDMARKS
from guidenav.mapping.route_names import MAX_ROUTE_NAME, check_route_name
from guidenav.mapping.store import MapStore
from guidenav.review.edits import EditSession
from guidenav.review.findings import KeyframeFindings, ReviewConfig
from guidenav.review.http_guards import BodyLimit, HostCheck, SecurityHeaders, ServeLimits
from guidenav.review.measuring import FindingsWorker, MeasureCache, keyframe_findings
from guidenav.review.route_view import (
    VIEW_HEIGHT,
    VIEW_WIDTH,
    KeyframeDot,
    RouteView,
    findings_json,
    route_rows,
    route_view,
)

_HERE = Path(__file__).parent
# Read once at start: the static files are fixed, never looked up by a request's path.
_STATIC = {
    "review.js": ("text/javascript", (_HERE / "static" / "review.js").read_bytes()),
    "review.css": ("text/css", (_HERE / "static" / "review.css").read_bytes()),
}
THUMB_WIDTH = 160
_THUMB_CACHE = 4096  # thumbnails kept in memory (about 5 kB each)
_VIEW_CACHE = 4  # route views kept (figures only, no images)


@dataclass
class ReviewState:
    path: Path
    token: str
    read_only: bool
    config: ReviewConfig = field(default_factory=ReviewConfig)
    store: MapStore | None = None
    session: EditSession | None = None
    worker: FindingsWorker | None = None
    views: OrderedDict = field(default_factory=OrderedDict)
    thumbs: OrderedDict = field(default_factory=OrderedDict)

    def view(self, route: str) -> RouteView:
        """The route's view at its current revision (read once per revision)."""
        key = (route, self.store.route_revision(route))
        if key not in self.views:
            self.views[key] = route_view(self.store, route, key[1])
            while len(self.views) > _VIEW_CACHE:
                self.views.popitem(last=False)
        return self.views[key]

    def keyframe_findings(self, view: RouteView, dot: KeyframeDot) -> tuple[KeyframeFindings, bool]:
        """(the keyframe's findings, whether they are the route's own): measured from the keyframe
        and its neighbours where the route's are not ready, which then lack only "almost the same
        as the one before" (it needs the route's median image change)."""
        outcome = self.worker.outcome(view.info.name, view.revision)
        if outcome is not None and outcome.findings is not None:
            return outcome.findings.keyframes[dot.index], True
        scores = [d.score for d in view.dots]
        found = keyframe_findings(self.store, view.info.name, dot.index, scores, self.worker.cache, math.nan)
        return found, False


class _HttpError(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


def _route_name(state: ReviewState, value: Any) -> str:
    if not isinstance(value, str) or value not in state.store.route_names():
        raise _HttpError(404, f"{state.path} has no route {value!r}")
    return value


def _index(view: RouteView, value: Any) -> int:
    if isinstance(value, str) and re.fullmatch(r"-?[0-9]{1,9}", value, re.ASCII):
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < len(view.dots):
        last = len(view.dots) - 1
        raise _HttpError(404, f"route {view.info.name!r} has no keyframe {value!r} (it has 0..{last})")
    return value


def _text(body: dict, key: str, limit: int = 200) -> str:
    value = body.get(key, "")
    if not isinstance(value, str) or len(value) > limit:
        raise _HttpError(400, f"{key} must be text of at most {limit} characters")
    return value


def create_app(
    path: str | Path,
    *,
    token: str | None = None,
    read_only: bool = False,
    allowed_hosts: list[str] | None = None,
    config: ReviewConfig | None = None,
    limits: ServeLimits | None = None,
) -> SecurityHeaders:
    """The review app for the map file at ``path`` (opened when the app starts), behind the
    guards of review.http_guards; ``allowed_hosts``: the names the Host header may give (None:
    any, for a caller that checks it itself)."""
    state = ReviewState(Path(path), token or secrets.token_urlsafe(24), read_only, config or ReviewConfig())
    templates = Jinja2Templates(directory=str(_HERE / "templates"))

    def page(request: Request, name: str, **context: Any) -> Response:
        context.update(token=state.token, read_only=state.read_only, path=state.path, quote=quote)
        return templates.TemplateResponse(request, name, context)

    async def index(request: Request) -> Response:
        return page(request, "routes.html", rows=route_rows(state.store))

    async def route_page(request: Request) -> Response:
        name = _route_name(state, request.query_params.get("name"))
        view = state.view(name)
        if not view.dots:
            raise _HttpError(404, f"route {name!r} has no keyframes yet: nothing to review")
        selected = _index(view, request.query_params.get("kf", "0"))
        return page(
            request,
            "route.html",
            view=view,
            dot=view.dots[selected],
            findings=None,  # the script asks for the panel's: the route view decodes no image
            landmarks=LANDMARKS,
            undo_label=state.session.undo_label,
            width=VIEW_WIDTH,
            height=VIEW_HEIGHT,
            max_route_name=MAX_ROUTE_NAME,
        )

    async def keyframe_panel(request: Request) -> Response:
        view = state.view(_route_name(state, request.query_params.get("name")))
        dot = view.dots[_index(view, request.query_params.get("kf"))]
        findings, whole_route = state.keyframe_findings(view, dot)
        return page(
            request,
            "keyframe.html",
            view=view,
            dot=dot,
            findings=findings,
            whole_route=whole_route,
            landmarks=LANDMARKS,
        )

    async def route_findings(request: Request) -> Response:
        view = state.view(_route_name(state, request.query_params.get("name")))
        shown = request.query_params.get("revision", view.revision)
        if shown != view.revision:
            raise MapConflictError(
                f"route {view.info.name!r} has changed since this page was loaded: reload it"
            )
        outcome = state.worker.outcome(view.info.name, view.revision)
        if outcome is None:
            return JSONResponse({"ready": False})
        if outcome.findings is None:
            raise GuideNavError(f"the keyframes could not be measured: {outcome.error}")
        return JSONResponse(findings_json(outcome.findings))

    def _keyframe_of(request: Request) -> tuple[str, int]:
        name = _route_name(state, request.query_params.get("name"))
        return name, _index(state.view(name), request.query_params.get("kf"))

    async def image(request: Request) -> Response:
        name, index = _keyframe_of(request)
        return _image_response(state.store.keyframe_jpeg(name, index))

    async def thumb(request: Request) -> Response:
        name, index = _keyframe_of(request)
        jpeg = state.store.keyframe_jpeg(name, index)
        key = hashlib.sha1(jpeg).digest()  # by the image, so an edit elsewhere in the route keeps it
        if key not in state.thumbs:
            state.thumbs[key] = _thumbnail(jpeg)
            while len(state.thumbs) > _THUMB_CACHE:
                state.thumbs.popitem(last=False)
        return _image_response(state.thumbs[key])

    async def favicon(request: Request) -> Response:
        return Response(status_code=204)  # none: browsers ask anyway

    async def static(request: Request) -> Response:
        if request.path_params["name"] not in _STATIC:
            raise _HttpError(404, "no such file")
        media_type, content = _STATIC[request.path_params["name"]]
        return Response(content, media_type=media_type)

    def edit(handler):
        async def endpoint(request: Request) -> Response:
            if not secrets.compare_digest(request.headers.get("x-guidenav-token", ""), state.token):
                raise _HttpError(403, "this page's session token is missing or wrong: reload the page")
            if state.read_only:
                raise _HttpError(403, f"{state.path} is open read-only (--read-only): edits are refused")
            try:
                body = await request.json()
            except (ValueError, RecursionError) as exc:
                raise _HttpError(400, "the request body must be a JSON object") from exc
            if not isinstance(body, dict):
                raise _HttpError(400, "the request body must be a JSON object")
            done = handler(body)
            return JSONResponse(dataclasses.asdict(done))

        return endpoint

    def revision_of(body: dict) -> str:
        revision = body.get("revision")
        if not isinstance(revision, str):
            raise _HttpError(400, "an edit must name the route revision it was made on")
        return revision

    def drop(body: dict):
        view = state.view(_route_name(state, body.get("route")))
        indices = body.get("indices")
        if not isinstance(indices, list) or not indices:
            raise _HttpError(400, "indices must be a non-empty list of keyframe indices")
        return state.session.drop(view.info.name, [_index(view, i) for i in indices], revision_of(body))

    def mark(body: dict):
        view = state.view(_route_name(state, body.get("route")))
        landmark = _text(body, "landmark")
        if landmark not in LANDMARKS:
            raise _HttpError(400, f"landmark must be one of {', '.join(LANDMARKS)}, got {landmark!r}")
        index = _index(view, body.get("index"))
        note = _text(body, "note")
        return state.session.add_landmark(view.info.name, index, landmark, note, revision_of(body))

    def unmark(body: dict):
        view = state.view(_route_name(state, body.get("route")))
        index = _index(view, body.get("index"))
        position = body.get("position")
        valid = isinstance(position, int) and not isinstance(position, bool)
        if not valid or not 0 <= position < len(view.dots[index].landmarks):
            raise _HttpError(404, f"keyframe {index} has no landmark number {position!r}")
        return state.session.remove_landmark(view.info.name, index, position, revision_of(body))

    def rename(body: dict):
        name = _route_name(state, body.get("route"))
        return state.session.rename(name, check_route_name(body.get("new_name")), revision_of(body))

    def undo(body: dict):
        route = body.get("route")
        if not isinstance(route, str):
            raise _HttpError(400, "an undo must name the route its page shows")
        return state.session.undo(route, revision_of(body))

    @contextlib.asynccontextmanager
    async def lifespan(app: Starlette):
        state.store = MapStore(state.path, read_only=state.read_only)  # opened on the loop's thread
        state.session = EditSession(state.store)
        state.worker = FindingsWorker(state.path, MeasureCache(state.config))
        state.worker.start()
        try:
            yield
        finally:
            state.worker.stop()
            state.store.close()

    async def http_error(request: Request, exc: _HttpError) -> Response:
        return JSONResponse({"error": str(exc)}, status_code=exc.status)

    async def conflict(request: Request, exc: MapConflictError) -> Response:
        return JSONResponse({"error": str(exc)}, status_code=409)

    async def refused(request: Request, exc: GuideNavError) -> Response:
        return JSONResponse({"error": str(exc)}, status_code=400)

    routes = [
        Route("/", index),
        Route("/route", route_page),
        Route("/keyframe", keyframe_panel),
        Route("/findings", route_findings),
        Route("/image", image),
        Route("/thumb", thumb),
        Route("/static/{name:str}", static),
        Route("/favicon.ico", favicon),
        Route("/edit/drop", edit(drop), methods=["POST"]),
        Route("/edit/mark", edit(mark), methods=["POST"]),
        Route("/edit/unmark", edit(unmark), methods=["POST"]),
        Route("/edit/rename", edit(rename), methods=["POST"]),
        Route("/edit/undo", edit(undo), methods=["POST"]),
    ]
    app = Starlette(
        routes=routes,
        lifespan=lifespan,
        exception_handlers={_HttpError: http_error, MapConflictError: conflict, GuideNavError: refused},
    )
    # Outside Starlette's own error handling, so that its 500 passes the guards too.
    guarded = BodyLimit(app, (limits or ServeLimits()).max_body_bytes)
    return SecurityHeaders(guarded if allowed_hosts is None else HostCheck(guarded, allowed_hosts))


def _image_response(jpeg: bytes) -> Response:
    # An index names another image after a drop, so the browser must not keep it.
    return Response(jpeg, media_type="image/jpeg", headers={"Cache-Control": "no-store"})


def _thumbnail(jpeg: bytes) -> bytes:
    image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    height = max(1, round(image.shape[0] * THUMB_WIDTH / image.shape[1]))
    small = cv2.resize(image, (THUMB_WIDTH, height), interpolation=cv2.INTER_AREA)
    return cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 80])[1].tobytes()
