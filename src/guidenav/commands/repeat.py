"""``guidenav repeat --map FILE --route NAME --source SPEC --robot null|ros2|go2``: walk a taught route."""

from __future__ import annotations

import argparse
import math
import signal
import sys
from contextlib import ExitStack

from guidenav.arguments import add_parser, settings_epilog
from guidenav.config import load_yaml, merge, parse_overrides, with_settings
from guidenav.errors import GuideNavError
from guidenav.runtime.announcer import ANNOUNCERS, Announcer, create_announcer
from guidenav.runtime.loop import LoopConfig, RepeatLoop, RowSink
from guidenav.runtime.pipeline import RepeatSettings, build_pipeline, settings_from_dict
from guidenav.runtime.stops import TURN_MODES
from guidenav.runtime.traveller import KEY_HELP, CommandSource, KeyboardCommands, TravellerControl


def _epilog() -> str:
    return settings_epilog(RepeatSettings, extra=[KEY_HELP + " (when stdin is a terminal)"], config_file=True)


def register(sub) -> None:
    parser = add_parser(
        sub, "repeat", "repeat a taught route: drive the robot along it from live frames", epilog=_epilog()
    )
    parser.add_argument("--map", required=True, help="map file made by `guidenav teach`")
    parser.add_argument("--route", required=True, help="route name in the map file")
    parser.add_argument(
        "--source", required=True, help="frame source: cam:0, ros2:/image_raw, folder:DIR, ..."
    )
    # No choices= list: listing the robots imports their DDS modules, on every command's start.
    # No argparse default: a flag left out must not override a config file's robot.
    parser.add_argument(
        "--robot",
        default=argparse.SUPPRESS,
        help="robot interface, as --set robot.name=NAME; `guidenav backends robot` lists them "
        "(default: null)",
    )
    parser.add_argument("--rate", type=float, default=10.0, help="control rate in Hz")
    parser.add_argument("--fps", type=float, default=None, help="frame rate of a folder/video recording")
    parser.add_argument("--odom-topic", default=None, help="nav_msgs/Odometry topic of a bag source")
    parser.add_argument("--telemetry", default=None, metavar="OUT.jsonl", help="write one JSON line per tick")
    parser.add_argument("--rerun", default=None, metavar="OUT.rrd", help="save a rerun recording (no viewer)")
    parser.add_argument(
        "--announcer",
        default="auto",
        choices=["auto", *ANNOUNCERS.names()],
        help="auto: espeak-ng speech when installed, else text",
    )
    parser.add_argument(
        "--dds-traveller",
        action="store_true",
        help="join the ROS 2 graph as the node /guidenav: take traveller commands from "
        "/guidenav/traveller_command, publish events on /guidenav/events and the state on /guidenav/state "
        "(DDS, $ROS_DOMAIN_ID)",
    )
    parser.add_argument("--wait-for-start", action="store_true", help="stand until told to start")
    parser.add_argument(
        "--turns",
        default=argparse.SUPPRESS,
        choices=TURN_MODES,
        help="auto: take the taught turns on its own; on-command: stop before each, say which way, and "
        "turn on the traveller's go (as --set stops.turns=MODE; default: auto). Curbs and crossings "
        "always wait for go",
    )
    parser.add_argument(
        "--allow-incomplete",
        action="store_true",
        help="repeat a route whose teach was interrupted (it ends where the teach stopped)",
    )
    parser.add_argument("--max-seconds", type=float, default=None, help="stop gently after this many seconds")
    parser.add_argument("--config", default=None, metavar="YAML", help="settings file (sections as in --set)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a setting")
    parser.add_argument(
        "--weights",
        default=None,
        metavar="FILE",
        help="local Reloc3r checkpoint (.pth) or torch.hub folder, with --set pose.solver=reloc3r",
    )
    parser.set_defaults(func=run)


def _terminate_as_interrupt(signum, frame) -> None:
    """SIGTERM/SIGHUP unwind like Ctrl-C, so the loop's cleanup sends the robot a stop."""
    raise KeyboardInterrupt


def _traveller_io(args) -> tuple[Announcer, list[CommandSource], RowSink | None]:
    """The announcer, the command sources (the keyboard, plus the DDS topics when asked for)
    and the state topic's publisher (None without DDS)."""
    announcer: Announcer = create_announcer(args.announcer)
    sources: list[CommandSource] = [KeyboardCommands()]
    if not args.dds_traveller:
        return announcer, sources, None
    try:
        from guidenav.runtime.traveller_topic import DdsAnnouncer, DdsStatePublisher, DdsTravellerCommands
    except ImportError as exc:
        raise GuideNavError(f"--dds-traveller needs cyclonedds (install guidenav[ros2]): {exc}") from exc
    sources.append(DdsTravellerCommands())
    return DdsAnnouncer(local=announcer), sources, DdsStatePublisher()


def run(args) -> int:
    if not (math.isfinite(args.rate) and args.rate > 0):
        raise GuideNavError(f"--rate must be a positive number, got {args.rate}")
    if args.max_seconds is not None and not args.max_seconds > 0:
        raise GuideNavError(f"--max-seconds must be positive, got {args.max_seconds}")
    raw = merge(load_yaml(args.config) if args.config else {}, parse_overrides(args.set))
    raw["robot"] = with_settings(raw.get("robot", {}), {"name": getattr(args, "robot", None)})
    if getattr(args, "turns", None) is not None:
        raw["stops"] = {**raw.get("stops", {}), "turns": args.turns}
    if args.weights is not None:
        solver = raw.get("pose", {}).get("solver") if isinstance(raw.get("pose"), dict) else None
        if (solver.get("name") if isinstance(solver, dict) else solver) != "reloc3r":
            raise GuideNavError(
                "--weights is the Reloc3r pose stage's checkpoint: add --set pose.solver=reloc3r"
            )
        raw["pose"]["solver"] = with_settings(solver, {"checkpoint": args.weights})
    settings = settings_from_dict(raw)
    from guidenav.runtime.rerun_log import RerunLogger
    from guidenav.runtime.robots import create_robot
    from guidenav.runtime.telemetry import TelemetryWriter
    from guidenav.sources import open_source

    previous = {s: signal.signal(s, _terminate_as_interrupt) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        with ExitStack() as stack:
            robot = create_robot(settings.robot.name, settings.robot.settings)
            try:
                pipeline = build_pipeline(
                    args.map, args.route, settings, robot=robot, allow_incomplete=args.allow_incomplete
                )
            except BaseException:
                robot.close()  # nothing drives it yet; its transport and log are released
                raise
            if not pipeline.route.complete:
                print(
                    f"repeat: warning: route {args.route!r} is incomplete; it ends where its teach "
                    "stopped, which is not the destination",
                    file=sys.stderr,
                )
            stack.callback(pipeline.driver.close)  # also on errors before the loop starts
            # A recording is replayed at its own pace (a folder as fast as the disk allows would
            # pretend the pipeline keeps up with a camera it never had to); a live source is
            # paced by the world, and has no pace to keep.
            source = stack.enter_context(
                open_source(args.source, fps=args.fps, odom_topic=args.odom_topic, realtime=True)
            )
            telemetry = TelemetryWriter(args.telemetry) if args.telemetry else None
            if telemetry is not None:
                stack.callback(telemetry.close)
            rerun = RerunLogger(args.rerun, pipeline.keyframe_images) if args.rerun else None
            if rerun is not None:
                stack.callback(rerun.close)
            announcer, sources, state = _traveller_io(args)
            stack.callback(announcer.close)
            if state is not None:
                stack.callback(state.close)
            traveller = TravellerControl(sources, wait_for_start=args.wait_for_start)
            stack.callback(traveller.close)
            loop = RepeatLoop(
                pipeline,
                source,
                announcer,
                traveller,
                LoopConfig(rate_hz=args.rate, max_seconds=args.max_seconds),
                telemetry,
                rerun,
                state=state,
            )
            loop.run()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
