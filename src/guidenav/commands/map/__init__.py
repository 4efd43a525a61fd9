"""``guidenav map ls|info|show|review|drop|annotate|rename|export|check``: inspect and edit map files.

These are the trainer's tools: review the keyframes of a route on a web page or a contact
sheet, drop the bad ones, mark landmarks, and export everything to plain JPEG + CSV. The review
page edits through the same ``MapStore`` calls as these commands.

This module only declares the subcommands and their options; each group's work is in its own
module: reading (``listing``: ls, info), checking (``check``: check, --repair), editing
(``edit``: drop, annotate, rename, review) and writing out (``export``: show, export).
"""

from __future__ import annotations

from guidenav.arguments import add_parser, number_option, settings_epilog, settings_lines
from guidenav.commands.map.check import run_check
from guidenav.commands.map.edit import run_annotate, run_drop, run_rename, run_review
from guidenav.commands.map.export import (
    MAX_SHEET_COLUMNS,
    MAX_THUMB_WIDTH,
    MIN_THUMB_WIDTH,
    run_export,
    run_show,
)
from guidenav.commands.map.listing import run_info, run_ls
from guidenav.config import INT_LIMIT, Bounds
from guidenav.mapping.map_schema import LANDMARKS, MAX_LANDMARK_OFFSET_M
from guidenav.output_paths import add_force_flag
from guidenav.review.findings import ReviewConfig
from guidenav.review.http_guards import ServeLimits
from guidenav.review.server import DEFAULT_HOST, DEFAULT_PORT

INDEX = Bounds(ge=0, le=INT_LIMIT)  # a route's keyframes, and a keyframe's landmarks, count from 0


def register(sub) -> None:
    parser = add_parser(sub, "map", "inspect and edit map files")
    msub = parser.add_subparsers(dest="map_command", metavar="ACTION")
    msub.required = True

    p = add_parser(msub, "ls", "list the routes of a map file")
    p.add_argument("file")
    p.set_defaults(func=run_ls)

    p = add_parser(msub, "info", "keyframes, length, size and descriptor of one route")
    p.add_argument("file")
    p.add_argument("route")
    p.add_argument("--json", help="also write all of it, with MB/km by part, to this JSON file")
    add_force_flag(p)
    p.set_defaults(func=run_info)

    p = add_parser(msub, "show", "contact sheet of a route's keyframes (index, quality, landmarks)")
    p.add_argument("file")
    p.add_argument("route")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--columns", type=int, default=6, help=f"thumbnails per row (1..{MAX_SHEET_COLUMNS})")
    p.add_argument(
        "--thumb-width",
        type=int,
        default=200,
        help=f"thumbnail width in pixels ({MIN_THUMB_WIDTH}..{MAX_THUMB_WIDTH})",
    )
    add_force_flag(p)
    p.set_defaults(func=run_show)

    p = add_parser(
        msub,
        "review",
        "serve a local web page to see, clean and annotate the file's routes",
        epilog=settings_epilog(ReviewConfig, extra=settings_lines(ServeLimits, "server.")),
    )
    p.add_argument("file")
    p.add_argument("--route", default=None, help="route to open first (without it: the list of routes)")
    port = number_option(int, "port to serve on (0: any free port)", ge=0, le=65535)
    p.add_argument("--port", default=DEFAULT_PORT, **port)
    p.add_argument(
        "--host",
        default=DEFAULT_HOST,
        help="address to serve on (0.0.0.0 or '::' for every interface); anything but this computer's own "
        "(127.0.0.1) is warned about, and a URL is printed for each address served on",
    )
    p.add_argument(
        "--allow-host",
        action="append",
        default=[],
        metavar="NAME",
        help="another name the page may be reached by (e.g. robot.local), besides the addresses "
        "served on; repeatable. Requests naming any other host are refused",
    )
    p.add_argument("--read-only", action="store_true", help="open the map read-only: look, edit nothing")
    p.add_argument("--no-browser", action="store_true", help="only print the page's URL")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="review setting override (server.max_body_bytes: the request size limit)",
    )
    p.set_defaults(func=run_review)

    p = add_parser(msub, "drop", "remove keyframes (the rest are renumbered 0..N-1)")
    p.add_argument("file")
    p.add_argument("route")
    p.add_argument("indices", nargs="+", metavar="IDX", **number_option(int, "keyframes to drop", INDEX))
    p.set_defaults(func=run_drop)

    p = add_parser(msub, "export", "write a route's keyframes as JPEG files + keyframes.csv")
    p.add_argument("file")
    p.add_argument("route")
    p.add_argument("dir", help="folder to write (created if missing; must be empty unless --force)")
    p.add_argument(
        "--force",
        action="store_true",
        help="write into a folder that has files (same names are replaced; a link is replaced, not "
        "followed; never a map)",
    )
    p.set_defaults(func=run_export)

    p = add_parser(msub, "annotate", "mark a landmark on a keyframe, or remove one")
    p.add_argument("file")
    p.add_argument("route")
    p.add_argument("index", metavar="IDX", **number_option(int, "the keyframe", INDEX))
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--landmark", choices=LANDMARKS, help="landmark to add")
    remove = number_option(int, "remove the keyframe's N-th landmark (0: the first listed)", INDEX)
    what.add_argument("--remove", metavar="N", **remove)
    p.add_argument("--note", default="", help="free text for the trainer, e.g. 'curb drops 15 cm'")
    p.add_argument(
        "--at-m",
        default=0.0,
        metavar="M",
        **number_option(
            float,
            "the landmark lies M metres along the path past the keyframe (negative: before it); "
            "a curb's stop point is where the robot's centre stands (default: 0, at the keyframe)",
            ge=-MAX_LANDMARK_OFFSET_M,
            le=MAX_LANDMARK_OFFSET_M,
        ),
    )
    p.set_defaults(func=run_annotate)

    p = add_parser(msub, "rename", "give a route another name")
    p.add_argument("file")
    p.add_argument("route")
    p.add_argument("new_name", metavar="NEW_NAME")
    p.set_defaults(func=run_rename)

    p = add_parser(
        msub,
        "check",
        "check a route's keyframe numbering and stored data, and that it matches a descriptor "
        "configuration (current defaults unless --set)",
    )
    p.add_argument("file")
    p.add_argument("route")
    p.add_argument(
        "--repair",
        action="store_true",
        help="renumber keyframes 0..N-1 where their numbering has a gap, and store the checksums "
        "a route taught before schema 3 lacks once it passes (nothing else is changed)",
    )
    p.add_argument(
        "--descriptor", default=None, help="descriptor to check against (default: the route's own)"
    )
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="descriptor setting override"
    )
    p.add_argument(
        "--weights", default=None, help="local checkpoint of a learned descriptor (dinov3, cosplace)"
    )
    p.add_argument(
        "--hub-dir", default=None, help="local torch.hub directory of a learned descriptor (dinov3)"
    )
    p.set_defaults(func=run_check)
