"""``guidenav teach SOURCE --out FILE --route NAME``: record a route into a map file."""

from __future__ import annotations

import sys
from pathlib import Path

from guidenav.arguments import add_parser, settings_epilog
from guidenav.config import dataclass_from_dict, describe_defaults, parse_overrides
from guidenav.errors import GuideNavError
from guidenav.mapping.map_store import MapStore
from guidenav.mapping.selection import DEFAULT_SELECTOR, SELECTORS
from guidenav.mapping.teach import TeachConfig, teach
from guidenav.perception.descriptors import DEFAULT_DESCRIPTOR, create_descriptor
from guidenav.sources import SCHEMES, open_source
from guidenav.sources.recording import RECORD_IMAGE_TOPIC, RECORD_ODOM_TOPIC, bag_directory


def _epilog() -> str:
    selectors = [
        f"  selector.* ({entry.name}): {describe_defaults(entry.config_cls)}" for entry in SELECTORS.entries()
    ]
    sources = f"sources: {', '.join(s + ':' for s in SCHEMES)} e.g. folder:DIR, bag:DIR#/camera/image_raw"
    return settings_epilog(
        TeachConfig, extra=[*selectors, "  descriptor.*: see `guidenav backends descriptor`", sources]
    )


def register(sub) -> None:
    parser = add_parser(
        sub, "teach", "teach a route: turn a recording or a live camera into a map file", epilog=_epilog()
    )
    parser.add_argument(
        "source", help="frame source spec, e.g. folder:DIR, video:FILE, cam:0, bag:DIR#/topic"
    )
    parser.add_argument("--out", required=True, help="map file to create or add the route to")
    parser.add_argument("--route", required=True, help="name of the route in the map file")
    parser.add_argument(
        "--selector", default=DEFAULT_SELECTOR, choices=SELECTORS.names(), help="keyframe selector"
    )
    parser.add_argument(
        "--descriptor", default=DEFAULT_DESCRIPTOR, help="global descriptor (`guidenav backends descriptor`)"
    )
    parser.add_argument(
        "--weights", default=None, help="local checkpoint of a learned descriptor (dinov3, cosplace)"
    )
    parser.add_argument(
        "--hub-dir", default=None, help="local torch.hub directory of a learned descriptor (dinov3)"
    )
    parser.add_argument("--fps", type=float, default=None, help="frame rate for timestamps (folders: 10)")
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
        "--keep-partial",
        action="store_true",
        help="if the teach fails, keep what was taught as an incomplete route (default: leave no route)",
    )
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a setting")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def build_teach_config(overrides: dict) -> tuple[dict, dict, TeachConfig]:
    """Split ``--set`` overrides into (selector, descriptor, TeachConfig) settings."""
    selector_overrides = overrides.pop("selector", {})
    descriptor_overrides = overrides.pop("descriptor", {})
    if not isinstance(selector_overrides, dict) or not isinstance(descriptor_overrides, dict):
        raise GuideNavError("--set selector.KEY=VALUE / descriptor.KEY=VALUE need a key after the section")
    return (
        selector_overrides,
        descriptor_overrides,
        dataclass_from_dict(TeachConfig, overrides, where="teach"),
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


def run(args) -> int:
    selector_overrides, descriptor_overrides, config = build_teach_config(parse_overrides(args.set))
    descriptor_overrides = {**descriptor_overrides, **model_files(args)}
    selector = SELECTORS.create(args.selector, selector_overrides)
    # Cheapest checks first: a missing camera or file fails before a model is read from disk,
    # and neither leaves an empty map file behind.
    with open_source(args.source, fps=args.fps, odom_topic=args.odom_topic, realtime=args.realtime) as source:
        descriptor = create_descriptor(args.descriptor, descriptor_overrides)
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
