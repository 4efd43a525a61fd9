"""``guidenav map drop|annotate|rename|review``: the trainer's edits of a route.

Why a module of its own: these are the commands that change a map file. Each goes through
``MapStore``'s own edit calls, the same ones the review page (``map review``) makes, so an edit
from the terminal and one from the page are checked alike.
"""

from __future__ import annotations

from guidenav.config import dataclass_from_dict, parse_overrides
from guidenav.errors import MapFileError
from guidenav.mapping.store import MapStore
from guidenav.review.findings import ReviewConfig
from guidenav.review.http_guards import ServeLimits
from guidenav.review.server import ReviewServerConfig, serve


def run_drop(args) -> int:
    with MapStore(args.file) as store:
        problems = store.drop_problems(args.route, args.indices)
        if problems:  # a drop never builds on damage: only the damaged keyframes may go
            raise MapFileError(
                f"{store.path}: route {args.route!r} would still be unusable after the drop: {problems[0]}"
                + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else "")
                + "; `guidenav map check` lists every problem: drop those keyframes too, or teach again"
            )
        remaining = store.drop_keyframes(args.route, args.indices)
    print(
        f"route {args.route!r}: dropped {len(set(args.indices))}, "
        f"{remaining} keyframes remain (renumbered 0..{remaining - 1})"
    )
    return 0


def run_annotate(args) -> int:
    with MapStore(args.file) as store:
        if args.remove is not None:
            removed = store.remove_landmark(args.route, args.index, args.remove)
            print(f"route {args.route!r} keyframe {args.index}: removed {removed.get('type', '?')}")
            return 0
        annotations = store.annotate(args.route, args.index, args.landmark, args.note, at_m=args.at_m)
    marks = ", ".join(m["type"] for m in annotations["landmarks"])
    print(f"route {args.route!r} keyframe {args.index}: {marks}")
    return 0


def run_rename(args) -> int:
    with MapStore(args.file) as store:
        store.rename_route(args.route, args.new_name)
    print(f"route {args.route!r} is now {args.new_name!r}")
    return 0


def run_review(args) -> int:
    overrides = parse_overrides(args.set)
    limits = dataclass_from_dict(ServeLimits, overrides.pop("server", {}), "review server")
    config = dataclass_from_dict(ReviewConfig, overrides, "review")
    serve(
        ReviewServerConfig(
            path=args.file,
            route=args.route,
            host=args.host,
            port=args.port,
            read_only=args.read_only,
            open_browser=not args.no_browser,
            review=config,
            allow_hosts=tuple(args.allow_host),
            limits=limits,
        )
    )
    return 0
