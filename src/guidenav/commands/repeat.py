"""``guidenav repeat --map FILE --route NAME --source SPEC --robot null|ros2|go2``: walk a taught route."""

from __future__ import annotations

import argparse
import signal
import sys
from contextlib import ExitStack

from guidenav.arguments import FPS, add_parser, number_option, setting_bounds, settings_epilog
from guidenav.config import load_yaml, merge, parse_overrides, with_settings
from guidenav.errors import GuideNavError
from guidenav.output_paths import RunFiles, add_force_flag
from guidenav.repeat.build import RepeatSettings, build_pipeline, settings_from_dict
from guidenav.repeat.loop import LoopConfig, RepeatLoop, RowSink, deadman_trip_after_s, require_depth
from guidenav.traveller.announcer import ANNOUNCERS, Announcer, create_announcer
from guidenav.traveller.commands import KEY_HELP, CommandSource, KeyboardCommands, TravellerControl
from guidenav.traveller.stops import TURN_MODES


def _epilog() -> str:
    return settings_epilog(RepeatSettings, extra=[KEY_HELP + " (when stdin is a terminal)"], config_file=True)


def register(sub) -> None:
    parser = add_parser(
        sub, "repeat", "repeat a taught route: drive the robot along it from live frames", epilog=_epilog()
    )
    parser.add_argument("--map", required=True, help="map file made by `guidenav teach`")
    parser.add_argument("--route", required=True, help="route name in the map file")
    parser.add_argument(
        "--source",
        required=True,
        help="frame source: cam:0, ros2:/image_raw, folder:DIR, ...; the path-blocked stop's default "
        "safety.path.mode=depth needs a source with depth (realsense:), so any other is refused at start "
        "unless you say --set safety.path.mode=vision (or =off)",
    )
    # No choices= list: listing the robots imports their DDS modules, on every command's start.
    # No argparse default: a flag left out must not override a config file's robot.
    parser.add_argument(
        "--robot",
        default=argparse.SUPPRESS,
        help="robot interface, as --set robot.name=NAME; `guidenav backends robot` lists them "
        "(default: null)",
    )
    rate = setting_bounds(LoopConfig, "rate_hz")
    parser.add_argument("--rate", default=10.0, **number_option(float, "control rate in Hz", rate))
    parser.add_argument(
        "--fps", default=None, **number_option(float, "frame rate of a folder/video recording", FPS)
    )
    parser.add_argument("--odom-topic", default=None, help="nav_msgs/Odometry topic of a bag source")
    parser.add_argument("--telemetry", default=None, metavar="OUT.jsonl", help="write one JSON line per tick")
    parser.add_argument("--rerun", default=None, metavar="OUT.rrd", help="save a rerun recording (no viewer)")
    add_force_flag(parser)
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
    parser.add_argument(
        "--autostart",
        action="store_true",
        help="start at once instead of standing until the traveller says start (s key, `start` on the "
        "DDS topic): for tests and simulation, never for a robot with a traveller",
    )
    parser.add_argument(
        "--heartbeat",
        default=None,
        metavar="SECONDS",
        **number_option(
            float,
            "the deadman: the robot stands within SECONDS of the traveller's last heartbeat (`heartbeat` "
            "on /guidenav/traveller_command from the handle or phone app, or the h key held down); "
            "without it no deadman is active, and the start announcement says so",
            setting_bounds(LoopConfig, "heartbeat_s"),
        ),
    )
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
    limit = setting_bounds(LoopConfig, "max_seconds")
    parser.add_argument(
        "--max-seconds", default=None, **number_option(float, "stop gently after this many seconds", limit)
    )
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


def _traveller_io(args, stack: ExitStack) -> tuple[Announcer, list[CommandSource], list[RowSink]]:
    """The announcer, the command sources (the keyboard, plus the DDS topics when asked for)
    and the DDS publishers of each tick's state and events (none without DDS), each closed by
    ``stack``."""
    announcer: Announcer = create_announcer(args.announcer)
    stack.callback(announcer.close)
    sources: list[CommandSource] = [KeyboardCommands()]
    if not args.dds_traveller:
        return announcer, sources, []
    try:
        from guidenav.transport.rosout import RosoutPublisher
        from guidenav.traveller.topic import DdsEventPublisher, DdsStatePublisher, DdsTravellerCommands
    except ImportError as exc:
        raise GuideNavError(f"--dds-traveller needs cyclonedds (install guidenav[ros2]): {exc}") from exc
    sources.append(DdsTravellerCommands())
    rosout = RosoutPublisher()  # the node's log: every event, and the warnings of guidenav's loggers
    stack.callback(rosout.close)  # after the event publisher's (callbacks run in reverse)
    rosout.capture()
    publishers: list[RowSink] = [DdsStatePublisher(), DdsEventPublisher(rosout=rosout)]
    for publisher in publishers:
        stack.callback(publisher.close)
    return announcer, sources, publishers


def _claim_outputs(args, settings: RepeatSettings):
    """The telemetry and rerun outputs, and the robot's command log, checked before anything
    starts: none may land on a map, the map in use, an input of this run or each other."""
    files = RunFiles(
        maps=[args.map], inputs=[args.config, args.weights], source=args.source, force=args.force
    )
    telemetry = files.output(args.telemetry, "--telemetry") if args.telemetry else None
    rerun = files.output(args.rerun, "--rerun") if args.rerun else None
    log_path = settings.robot.settings.get("log_path")
    if log_path:
        files.output(log_path, "robot.log_path", append=True)  # the robot opens it itself
    return telemetry, rerun


def run(args) -> int:
    # --rate, --max-seconds and --heartbeat are range-checked by their options (LoopConfig's ranges)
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
    telemetry_out, rerun_out = _claim_outputs(args, settings)
    from guidenav.repeat.rerun_log import RerunLogger
    from guidenav.repeat.telemetry import TelemetryWriter
    from guidenav.robots import create_robot
    from guidenav.sources import open_source

    previous = {s: signal.signal(s, _terminate_as_interrupt) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        with ExitStack() as stack:
            # A recording is replayed at its own pace (a folder as fast as the disk allows would
            # pretend the pipeline keeps up with a camera it never had to); a live source is
            # paced by the world, and has no pace to keep. Opened first, so that a source that
            # cannot serve this repeat (no depth for the path-blocked stop) is refused before
            # the route's features are loaded.
            source = stack.enter_context(
                open_source(
                    args.source,
                    fps=args.fps,
                    odom_topic=args.odom_topic,
                    realtime=True,
                    frame_limits=settings.frames,
                )
            )
            require_depth(settings.safety.path.mode, source.provides_depth)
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
            telemetry = TelemetryWriter(telemetry_out) if telemetry_out else None
            if telemetry is not None:
                stack.callback(telemetry.close)
            rerun = RerunLogger(rerun_out, pipeline.keyframe_images) if rerun_out else None
            if rerun is not None:
                stack.callback(rerun.close)
            announcer, sources, publishers = _traveller_io(args, stack)
            loop_config = LoopConfig(args.rate, args.max_seconds, heartbeat_s=args.heartbeat)
            traveller = TravellerControl(
                sources,
                wait_for_start=not args.autostart,
                heartbeat_s=args.heartbeat,
                trip_after_s=deadman_trip_after_s(loop_config, settings.safety, settings.speed),
            )
            stack.callback(traveller.close)
            loop = RepeatLoop(
                pipeline,
                source,
                announcer,
                traveller,
                loop_config,
                telemetry,
                rerun,
                sinks=publishers,
            )
            loop.run()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
