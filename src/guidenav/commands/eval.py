"""``guidenav eval vpr|heading|pose|route-frame``: measurements on real recordings (../shared/data)."""

from __future__ import annotations

from guidenav.commands import add_parser


def register(sub) -> None:
    import importlib

    parser = add_parser(sub, "eval", "evaluate place recognition, heading and relative pose on recorded data")
    evsub = parser.add_subparsers(dest="eval_command", metavar="WHAT")
    evsub.required = True
    for name in ("vpr", "heading", "pose", "route_frame"):
        importlib.import_module(f"guidenav.eval.{name}").register(evsub)
