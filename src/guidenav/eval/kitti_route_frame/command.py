"""``guidenav eval route-frame``: runs every KITTI excerpt through the protocol, prints the
structure, localization and degradation tables and writes the rows and per-frame records as JSON.

``--set KEY=VALUE`` edits the repeat settings the protocol reads (``pose.*``, ``measurement.*``,
``route_frame.*``), as ``guidenav repeat --set`` does, and ``--teach-set structure.KEY=VALUE`` the
teach's structure settings, as ``guidenav teach --set`` does; ``--degrade`` localizes the query
frames again in ``pnp`` mode, degraded at each level (``eval.degradations``)."""

from __future__ import annotations

import argparse
import time

from guidenav.arguments import add_parser
from guidenav.config import parse_overrides
from guidenav.data_root import FROM_ENV, data_root
from guidenav.errors import GuideNavError
from guidenav.eval.degradations import DEFAULT_LEVELS, parse_degradations
from guidenav.eval.kitti_route_frame.protocol import (
    DEFAULT_WIDTH,
    DISTANCE_ERROR,
    KITTI_CAMERA_HEIGHT_M,
    SEED,
    YAW_DRIFT_DEG_PER_M,
)
from guidenav.eval.kitti_route_frame.report import (
    DEGRADED_COLUMNS,
    RESULT_COLUMNS,
    STRUCTURE_COLUMNS,
    degraded_rows,
    result_rows,
    structure_table_row,
)
from guidenav.eval.kitti_route_frame.run import MODES, evaluate_sequence
from guidenav.eval.pose_datasets import KITTI, load_kitti
from guidenav.eval.pose_report import dataset_dir, markdown_table
from guidenav.mapping.map_blobs import DESCRIPTOR_ENCODINGS, KeyframeImageConfig
from guidenav.mapping.structure_config import StructureConfig
from guidenav.output_paths import add_force_flag, claim
from guidenav.provenance import write_json
from guidenav.repeat.build import RepeatSettings, settings_from_dict
from guidenav.teach.run import teach_config

# the repeat settings this protocol reads (the mount is KITTI's, the coarse stage an oracle)
READ_SECTIONS = ("pose", "measurement", "route_frame")


def repeat_settings(pairs: list[str]) -> tuple[RepeatSettings, dict]:
    """``--set`` pairs -> the repeat settings and the overrides as given; a section the protocol
    does not read, or ``measurement.mode`` (each row sets its own), is a one-line error."""
    overrides = parse_overrides(pairs)
    unread = sorted(set(overrides) - set(READ_SECTIONS))
    if unread:
        raise GuideNavError(
            f"--set {unread[0]}.*: eval route-frame reads only {', '.join(s + '.*' for s in READ_SECTIONS)}"
        )
    if "mode" in overrides.get("measurement", {}):
        raise GuideNavError("--set measurement.mode: eval route-frame runs every mode, one row each")
    return settings_from_dict(overrides), overrides


def teach_structure(pairs: list[str]) -> tuple[StructureConfig, dict]:
    """``--teach-set`` pairs -> the teach's structure settings and the overrides as given; any
    section but ``structure``, or the camera mount (KITTI's own), is a one-line error."""
    overrides = parse_overrides(pairs, "--teach-set")
    unread = sorted(set(overrides) - {"structure"})
    if unread:
        raise GuideNavError(f"--teach-set {unread[0]}.*: eval route-frame reads only structure.*")
    mount = sorted({"camera_height_m", "camera_pitch_deg"} & set(overrides.get("structure", {})))
    if mount:
        raise GuideNavError(f"--teach-set structure.{mount[0]}: the camera mount is KITTI's own")
    return teach_config(overrides).structure, overrides


def _main(args: argparse.Namespace) -> int:
    settings, overrides = repeat_settings(args.set)
    structure, teach_overrides = teach_structure(args.teach_set)
    levels = parse_degradations(args.degrade)
    data = data_root(args.data)
    json_out = claim(args.json, "--json", force=args.force, folders=[data])
    start = time.perf_counter()
    root = dataset_dir(data, KITTI)
    if args.width < 160:
        raise GuideNavError(f"--width must be at least 160 px, got {args.width}")
    sequences = [
        evaluate_sequence(
            seq,
            width=args.width,
            points_encoding=args.points_encoding,
            settings=settings,
            levels=tuple(levels),
            structure=structure,
        )
        for seq in load_kitti(root)
    ]
    elapsed = time.perf_counter() - start
    rows = result_rows(sequences, MODES)
    degraded = degraded_rows(sequences, [level.name for level in levels])
    size = sequences[0]["image_size"]
    print(
        f"KITTI excerpts, route frame: even frames taught, odd frames localized; {size[0]}x{size[1]}; "
        f"odometry {DISTANCE_ERROR:.0%} distance (scale) error and {YAW_DRIFT_DEG_PER_M} deg/m yaw drift, "
        f"teach and repeat drawn independently (seed {SEED})"
    )
    print("\nTeach-time structure")
    print(markdown_table([structure_table_row(s["structure"]) for s in sequences], STRUCTURE_COLUMNS))
    print(
        "\nLocalization of the odd frames (pnp: new estimator; two_view: today's pose stage; odometry: no "
        "measurement)"
    )
    print(markdown_table(rows, RESULT_COLUMNS))
    print(
        "\npnp with degraded query frames (eval.degradations, the simulator's levels; keyframes untouched), "
        f"pooled; settings: {' '.join(args.set + args.teach_set) or 'the defaults'}"
    )
    print(markdown_table(degraded, DEGRADED_COLUMNS))
    print(f"\n{elapsed:.0f} s")
    write_json(
        json_out,
        {
            "protocol": {
                "teach": "even frames",
                "repeat": "odd frames",
                "image_width": args.width,
                "points_encoding": args.points_encoding,
                "seed": SEED,
                "distance_error": DISTANCE_ERROR,
                "yaw_drift_deg_per_m": YAW_DRIFT_DEG_PER_M,
                "noise": "per run: distance scale error +-2 %, yaw drift +-0.5 deg/m, signs seeded",
                "camera_height_m": KITTI_CAMERA_HEIGHT_M,
                "coarse_stage": "oracle: the keyframe nearest the truth",
                "settings": overrides,
                "teach_settings": teach_overrides,
                "degradations": [vars(level) for level in levels],
            },
            "rows": rows,
            "degraded_rows": degraded,
            "sequences": sequences,
            "seconds": elapsed,
        },
    )
    return 0


def register(evsub) -> None:
    parser = add_parser(
        evsub,
        "route-frame",
        "route-frame localization on KITTI: even frames taught, odd frames localized, PnP vs two-view",
    )
    parser.add_argument("--data", default=FROM_ENV, help="folder holding kitti_odometry_excerpts")
    parser.add_argument("--json", default=None, help="write the rows and per-frame records as JSON here")
    add_force_flag(parser)
    parser.add_argument(
        "--width",
        type=int,
        default=DEFAULT_WIDTH,
        help="resize every frame to this width (intrinsics scaled to match)",
    )
    parser.add_argument(
        "--points-encoding",
        choices=["memory", *DESCRIPTOR_ENCODINGS],
        default=KeyframeImageConfig().descriptor_encoding,
        help="how the 3D points' descriptors are stored (memory: as built, no map-file round trip)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"repeat setting, as for guidenav repeat; read: {', '.join(s + '.*' for s in READ_SECTIONS)}",
    )
    parser.add_argument(
        "--teach-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="teach setting, as for guidenav teach; read: structure.* (the camera mount is KITTI's)",
    )
    parser.add_argument(
        "--degrade",
        default=DEFAULT_LEVELS,
        metavar="LIST",
        help="query-frame degradations, one pnp row each (comma-separated; knobs of a level joined by +): "
        "noise=S, exposure=G, motionblur=PX, dusk, night, harsh; none is the undegraded row",
    )
    parser.set_defaults(func=_main)
