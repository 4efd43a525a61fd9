"""``guidenav teach SOURCE --out FILE --route NAME``: record a route into a map file."""

from __future__ import annotations

import argparse
import sys
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

from guidenav.arguments import FPS, add_parser, number_option, settings_epilog, settings_lines
from guidenav.config import Choice, choice, dataclass_from_dict, parse_overrides, with_settings
from guidenav.errors import GuideNavError
from guidenav.mapping.route_names import check_route_name
from guidenav.mapping.store import MapStore
from guidenav.output_paths import RunFiles
from guidenav.perception.descriptors import DEFAULT_DESCRIPTOR, DESCRIPTORS
from guidenav.recording.topics import RECORD_IMAGE_TOPIC, RECORD_ODOM_TOPIC, bag_directory
from guidenav.sources import open_source, scheme_names
from guidenav.teach.marks import MARK_KEY_HELP, KeyboardMarks, MarkSource
from guidenav.teach.run import TeachConfig, teach, teach_config
from guidenav.teach.selection import DEFAULT_SELECTOR, SELECTORS


@dataclass(frozen=True)
class TeachBackends:
    """The two backends a teach runs with; ``--descriptor NAME`` and ``--selector NAME`` are
    ``--set descriptor.name=NAME`` and ``--set selector.name=NAME``."""

    descriptor: Choice = choice(DESCRIPTORS, DEFAULT_DESCRIPTOR)
    selector: Choice = choice(SELECTORS, DEFAULT_SELECTOR)


def _epilog() -> str:
    schemes = ", ".join(s + ":" for s in scheme_names())
    sources = f"sources: {schemes} e.g. folder:DIR, bag:DIR#/camera/image_raw"
    marking = MARK_KEY_HELP + " (when stdin is a terminal)"
    return settings_epilog(TeachConfig, extra=[*settings_lines(TeachBackends), sources, marking])


def register(sub) -> None:
    parser = add_parser(
        sub, "teach", "teach a route: turn a recording or a live camera into a map file", epilog=_epilog()
    )
    parser.add_argument(
        "source", help="frame source spec, e.g. folder:DIR, video:FILE, cam:0, bag:DIR#/topic"
    )
    parser.add_argument("--out", required=True, help="map file to create or add the route to")
    parser.add_argument("--route", required=True, help="name of the route in the map file")
    # No argparse default: a flag left out must not override ``--set selector.name=...``.
    parser.add_argument(
        "--selector",
        default=argparse.SUPPRESS,
        choices=SELECTORS.names(),
        help=f"keyframe selector, as --set selector.name=NAME (default: {DEFAULT_SELECTOR})",
    )
    parser.add_argument(
        "--descriptor",
        default=argparse.SUPPRESS,
        help="global descriptor, as --set descriptor.name=NAME; `guidenav backends descriptor` lists "
        f"them (default: {DEFAULT_DESCRIPTOR})",
    )
    parser.add_argument(
        "--weights", default=None, help="local checkpoint of a learned descriptor (dinov3, cosplace)"
    )
    parser.add_argument(
        "--hub-dir", default=None, help="local torch.hub directory of a learned descriptor (dinov3)"
    )
    parser.add_argument(
        "--fps", default=None, **number_option(float, "frame rate for timestamps (folders: 10)", FPS)
    )
    parser.add_argument("--odom-topic", default=None, help="nav_msgs/Odometry topic of a bag source")
    parser.add_argument(
        "--realtime", action="store_true", help="replay a recording at its own pace, like a live camera"
    )
    parser.add_argument(
        "--record",
        default=None,
        metavar="DIR",
        help="also record the raw stream (JPEG CompressedImage, odometry, camera info) as a new ROS 2 "
        "bag directory DIR holding DIR/DIR.mcap (a .mcap suffix is dropped from DIR); "
        f"re-teach with bag:DIR#{RECORD_IMAGE_TOPIC} --odom-topic {RECORD_ODOM_TOPIC}",
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing route of the same name, once the new teach has finished",
    )
    parser.add_argument(
        "--strict",
        action="store_true",
        help="stop at the first unusable frame (damaged, or not the route's size) instead of skipping it",
    )
    parser.add_argument(
        "--min-kept",
        type=float,
        default=argparse.SUPPRESS,
        metavar="SHARE",
        help="share of the frames (0..1) that must be usable, neither damaged nor of another size, for "
        f"the route to be saved; as --set min_kept=SHARE (default: {TeachConfig.min_kept})",
    )
    parser.add_argument(
        "--keep-partial",
        action="store_true",
        help="if the teach fails, keep what was taught as an incomplete route (default: leave no route)",
    )
    parser.add_argument(
        "--dds-trainer",
        action="store_true",
        help="take landmark marks from /guidenav/trainer_command (std_msgs/String: curb, crossing, door, "
        "destination, turn), marked where the robot stands; the terminal's keys mark them too",
    )
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a setting")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def build_teach_config(overrides: dict) -> tuple[TeachBackends, TeachConfig]:
    """``--set`` overrides as the teach's backends (``descriptor``, ``selector``) and its config."""
    overrides = dict(overrides)
    backends = {k: overrides.pop(k) for k in ("descriptor", "selector") if k in overrides}
    return (
        dataclass_from_dict(TeachBackends, backends, where="teach"),
        teach_config(overrides),
    )


def model_files(args) -> dict:
    """``--weights`` / ``--hub-dir`` as descriptor settings (only those given)."""
    return {k: v for k, v in (("weights", args.weights), ("hub_dir", args.hub_dir)) if v is not None}


def _remove_if_empty(path: Path) -> None:
    """A map file this teach created and left without a route is removed: nothing is lost."""
    try:
        with MapStore(path) as store:
            empty = not store.route_names() and not store.staging_routes()
    except GuideNavError:
        return
    if empty:
        path.unlink(missing_ok=True)


def _mark_sources(args, stack: ExitStack) -> list[MarkSource]:
    """The terminal's marking keys (on a TTY) and, with ``--dds-trainer``, the trainer's topic."""
    sources: list[MarkSource] = []
    keys = KeyboardMarks()
    stack.callback(keys.close)
    if keys.active:
        print(f"teach: {MARK_KEY_HELP}", file=sys.stderr)
        sources.append(keys)
    if args.dds_trainer:
        try:
            from guidenav.traveller.topic import DdsTrainerMarks
        except ImportError as exc:
            raise GuideNavError(f"--dds-trainer needs cyclonedds (install guidenav[ros2]): {exc}") from exc
        dds = DdsTrainerMarks()
        stack.callback(dds.close)
        sources.append(dds)
    return sources


def run(args) -> int:
    check_route_name(args.route)  # before any source is opened or model read
    overrides = parse_overrides(args.set)
    flags = {
        "descriptor": {"name": getattr(args, "descriptor", None), **model_files(args)},
        "selector": {"name": getattr(args, "selector", None)},
    }
    for key, given in flags.items():
        overrides[key] = with_settings(overrides.get(key, {}), given)
    if hasattr(args, "min_kept"):
        overrides["min_kept"] = args.min_kept
    backends, config = build_teach_config(overrides)
    selector = SELECTORS.build(backends.selector)
    if args.record:  # never into the map, the source's files or an existing folder
        RunFiles(maps=[args.out], inputs=[args.weights], source=args.source).new_folder(
            bag_directory(args.record), "--record"
        )
    # Cheapest checks first: a missing camera or file fails before a model is read from disk,
    # and neither leaves an empty map file behind.
    with (
        open_source(
            args.source,
            fps=args.fps,
            odom_topic=args.odom_topic,
            realtime=args.realtime,
            frame_limits=config.frames,
        ) as source,
        ExitStack() as stack,
    ):
        marks = _mark_sources(args, stack)
        descriptor = DESCRIPTORS.build(backends.descriptor)
        created = not Path(args.out).exists()
        try:
            with MapStore(args.out, create=True) as store:
                result = teach(
                    source,
                    descriptor,
                    selector,
                    store,
                    args.route,
                    config=config,
                    source_spec=args.source,
                    overwrite=args.overwrite,
                    record=args.record,
                    progress=not args.quiet,
                    strict=args.strict,
                    keep_partial=args.keep_partial,
                    marks=marks,
                )
        except BaseException:
            if created:
                _remove_if_empty(Path(args.out))
            raise
    kept = ", ".join(f"{n} {r}" for r, n in sorted(result.kept.items()))
    rejected = ", ".join(f"{n} {r}" for r, n in sorted(result.rejected.items())) or "none"
    length = f", {result.length_m:.1f} m" if result.length_m > 0 else ""
    print(
        f"route {result.route!r}: {result.keyframes} keyframes from {result.frames} frames{length} "
        f"({kept}; rejected: {rejected}) in {result.seconds:.1f} s ({result.fps:.0f} frames/s) -> {args.out}"
    )
    if result.skipped:
        counts = ", ".join(f"{n} {kind}" for kind, n in sorted(result.skipped.items()))
        print(
            f"teach: warning: {sum(result.skipped.values())} unusable frames skipped ({counts}; "
            f"first: {result.first_skipped}); --strict stops at the first",
            file=sys.stderr,
        )
    if result.stopped_by_user:
        print("teach: the live source was stopped with Ctrl-C; the route ends there", file=sys.stderr)
    if result.turns:
        listed = ", ".join(f"{t.direction} at keyframe {t.index}" for t in result.turns)
        print(f"turns proposed: {len(result.turns)} ({listed}); review them with `guidenav map review`")
    if result.marks:
        listed = ", ".join(f"{m.kind} at keyframe {m.keyframe}{m.at_m:+.1f} m" for m in result.marks)
        print(f"landmarks marked: {len(result.marks)} ({listed})")
    if result.scale_source == "none":
        print(f"3D points: none ({result.structure_reason or 'no scale source'})")
    else:
        print(
            f"3D points: {result.mean_points:.0f} per keyframe on "
            f"{result.keyframes_with_points}/{result.keyframes} keyframes, metric scale from "
            f"{result.scale_source.replace('_', ' ')} ({result.structure_seconds:.1f} s)"
        )
    if args.record:
        bag = bag_directory(args.record)
        odom = f" --odom-topic {RECORD_ODOM_TOPIC}" if result.has_odometry else ""
        print(
            f"raw stream recorded to the bag directory {bag} "
            f"(re-teach with bag:{bag}#{RECORD_IMAGE_TOPIC}{odom})",
            file=sys.stderr,
        )
    return 0
