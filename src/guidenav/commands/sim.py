"""``guidenav sim``: the simulated town.

``sim eval`` runs the closed-loop evaluation; ``sim world`` previews a town from the robot's camera.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from guidenav.arguments import SEED, SIM_ROUTE_M, SIM_TURNS, add_parser, number_option
from guidenav.config import parse_overrides
from guidenav.errors import GuideNavError
from guidenav.eval.closed_loop.evaluation import SPLITS
from guidenav.eval.closed_loop.metrics import (
    ablation_table,
    cause_table,
    contacts_text,
    markdown_table,
    per_km_text,
    totals,
)
from guidenav.eval.closed_loop.rules import ClosedLoopConfig
from guidenav.eval.closed_loop.scenario import ScenarioConfig, scenario_from_args
from guidenav.eval.closed_loop.walking import walking_table
from guidenav.extras import require
from guidenav.output_paths import OutputFile, add_force_flag, claim
from guidenav.provenance import source_commit
from guidenav.sim.condition_sets import CONDITION_SETS, DEFAULT_REPEAT, DEFAULT_TEACH
from guidenav.sim.conditions import KNOBS


def register(sub) -> None:
    parser = add_parser(sub, "sim", "simulated town: closed-loop evaluation and previews")
    simsub = parser.add_subparsers(dest="sim_command", metavar="SIM_COMMAND")
    simsub.required = True

    ev = add_parser(
        simsub, "eval", "teach and repeat simulated routes closed-loop; print a Table-2 style summary"
    )
    ev.add_argument(
        "--km", default=2.0, **number_option(float, "total route length to evaluate", gt=0, le=500)
    )
    ev.add_argument(
        "--route-length", default=300.0, **number_option(float, "length of each route (m)", SIM_ROUTE_M)
    )
    ev.add_argument(
        "--turns", default=6, **number_option(int, "minimum right-angle turns per route", SIM_TURNS)
    )
    ev.add_argument(
        "--conditions",
        default=argparse.SUPPRESS,  # absent unless given, so that a --conditions-set beside it is refused
        help=f"repeat conditions, comma separated from: {', '.join(KNOBS)} (e.g. pedestrians=6; "
        f"default: {DEFAULT_REPEAT})",
    )
    ev.add_argument(
        "--teach-conditions",
        default=argparse.SUPPRESS,
        help=f"conditions of the teach run (default: {DEFAULT_TEACH})",
    )
    ev.add_argument(
        "--conditions-set",
        default=argparse.SUPPRESS,
        choices=tuple(CONDITION_SETS),
        help="a named set of teach and repeat conditions, instead of --conditions and --teach-conditions: "
        + "; ".join(
            f"{name}: teach {s.teach}, repeat {s.repeat}" + (", with depth" if s.depth else "")
            for name, s in CONDITION_SETS.items()
        ),
    )
    ev.add_argument(
        "--depth",
        action="store_true",
        help="the camera has depth, as a RealSense: the path-blocked stop checks the walking corridor "
        "(crossing=N in --conditions sends pedestrians across the path)",
    )
    ev.add_argument("--seed", default=0, **number_option(int, "seed of towns, routes and noise", SEED))
    ev.add_argument(
        "--split",
        choices=SPLITS,
        default="dev",
        help="route seeds: 'dev' for tuning and tracing, 'old-test' the former test split (tuned on, "
        "so development routes now), 'test' only for the figures you report; no two share a route. "
        "Every run of test is counted in docs/TEST_SPLIT.md",
    )
    ev.add_argument(
        "--ablations",
        nargs="?",
        const="route",
        default="",
        choices=("route", "all", "speed", "path"),
        help="also run, one change each: pnp=off, odometry=off, heading_only, controller=polar "
        "('all' adds selector=distance, filter=single, speed_profile=off, path=vision and path=off; "
        "'speed' runs only speed_profile=off, the former speed steps; 'path' only path=vision, the "
        "vision-only path-blocked cue, and path=off)",
    )
    lateral = number_option(float, "start this far left of the route (m; negative: right)", ge=-5, le=5)
    ev.add_argument("--start-lateral", default=ClosedLoopConfig.start_lateral_m, **lateral)
    yaw = number_option(
        float, "start turned this far counter-clockwise from the route (deg)", ge=-180, le=180
    )
    ev.add_argument("--start-yaw", default=ClosedLoopConfig.start_yaw_deg, **yaw)
    ablated = number_option(int, "how many of the routes the ablations use", ge=0, le=1000)
    ev.add_argument("--ablation-routes", default=2, **ablated)
    ev.add_argument(
        "--xte-limit",
        default=ClosedLoopConfig.xte_limit_m,
        **number_option(float, "cross-track error (m) that counts as an intervention", gt=0, le=10),
    )
    ev.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="repeat setting override, e.g. controller.v_max=0.7 (see guidenav repeat --help)",
    )
    ev.add_argument(
        "--teach-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="teach setting of every route's map, e.g. structure.extractor.max_keypoints=512 to go with "
        "--set pose.extractor.max_keypoints=512 (see guidenav teach --help)",
    )
    ev.add_argument(
        "--sim-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="simulator setting, in teach and repeat alike: camera.* (camera.gait.pitch_deg=2.5, "
        "camera.sensor.read_noise_e=5; sim.gait.GaitConfig, sim.sensor.SensorConfig), robot.* "
        "(sim.robot.RobotConfig) or trainer.* (trainer.mark_reaction_s=[0.2,0.9]; sim.trainer.TrainerConfig)",
    )
    ev.add_argument(
        "--jobs",
        default=1,
        **number_option(int, "routes simulated at once, in worker processes (one per core)", ge=1, le=256),
    )
    ev.add_argument(
        "--work-dir",
        default=None,
        help="keep bags, maps and a route-frame trace PNG per repeat here (default: a temporary folder)",
    )
    ev.add_argument("--json", default=None, metavar="OUT", help="write the results as JSON")
    add_force_flag(ev)
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.set_defaults(func=run_eval)

    world = add_parser(simsub, "world", "render a town's route from the robot's camera, as a contact sheet")
    world.add_argument("--seed", default=0, **number_option(int, "seed of the town and route", SEED))
    world.add_argument(
        "--route-length", default=300.0, **number_option(float, "route length (m)", SIM_ROUTE_M)
    )
    world.add_argument("--turns", default=6, **number_option(int, "minimum right-angle turns", SIM_TURNS))
    world.add_argument("--conditions", default="noon", help="conditions to render under")
    world.add_argument("--teach-conditions", default="noon", help=argparse.SUPPRESS)
    world.add_argument(
        "--views", default=12, **number_option(int, "views sampled along the route", ge=1, le=1000)
    )
    world.add_argument("--out", default="sim_world.png", help="PNG to write")
    add_force_flag(world)
    world.set_defaults(func=run_world)


def run_eval(args) -> int:
    require("sim")  # one line naming the extra, not a traceback from a worker
    from guidenav.eval.closed_loop.evaluation import evaluate

    cfg = scenario_from_args(args)
    overrides = parse_overrides(args.set)
    stamp = source_commit()  # once: the code that runs is the code at the start
    json_out = claim(args.json, "--json", force=args.force)  # refused now, not after hours of routes

    def save(partial) -> None:
        if json_out is not None:
            _write_json(json_out, partial, cfg, stamp)

    run = evaluate(
        cfg,
        km=args.km,
        seed=args.seed,
        base_overrides=overrides,
        ablations=args.ablations,
        ablation_routes=args.ablation_routes,
        work_dir=Path(args.work_dir) if args.work_dir else None,
        progress=not args.quiet,
        on_route=save,
        jobs=args.jobs,
        split=args.split,
    )
    default = run.results["default"]
    named = f"condition set {cfg.conditions_set}, " if cfg.conditions_set else ""
    print(
        f"closed loop, split: {run.split} (seed {args.seed}), {named}teach: {cfg.teach_conditions.label}, "
        f"repeat: {cfg.repeat_conditions.label}"
    )
    print(markdown_table(default))
    t = totals(default)
    print(
        f"\nturn success {100 * t['turn_success_rate']:.1f} % ({t['turns_ok']}/{t['turns']}), "
        f"{per_km_text(t)} interventions/km, {contacts_text(t)} over "
        f"{t['distance_m'] / 1000:.2f} km ({run.split} split); curb stop error p95 "
        f"{t['walking']['stop_error_m'][1]:.2f} m against the true curb "
        f"({t['walking']['curb_stops']} stops)"
    )
    print(f"\ninterventions per km by cause ({run.split} split):")
    print(cause_table(default))
    acc = t["route_frame_error"]
    print(
        f"\nroute-frame localization vs ground truth, p50 / p95 over {acc['ticks']} tracking ticks: "
        f"along-track {acc['along_m'][0]:.3f} / {acc['along_m'][1]:.3f} m, "
        f"lateral {acc['lateral_m'][0]:.3f} / {acc['lateral_m'][1]:.3f} m, "
        f"heading {acc['heading_deg'][0]:.2f} / {acc['heading_deg'][1]:.2f} deg"
    )
    print(f"\ncurb stops, smoothness and cues ({run.split} split):")
    print(walking_table(t["walking"]))
    if len(run.results) > 1:
        n = max(len(r) for k, r in run.results.items() if k != "default")
        table = {f"default (first {n} routes)": default[:n]}
        table.update({k: r for k, r in run.results.items() if k != "default"})
        print("\nablations (same routes, one change each):")
        print(ablation_table(table))
    if json_out is not None:
        _write_json(json_out, run, cfg, stamp)
        print(f"results written to {args.json}", file=sys.stderr)
    if run.split == "test":
        print("a run of the test split: add it to the count in docs/TEST_SPLIT.md", file=sys.stderr)
    return 0


def _write_json(out: OutputFile, run, cfg: ScenarioConfig, stamp: dict) -> None:
    from guidenav.eval.closed_loop.evaluation import results_json

    data = {**stamp, **results_json(run, cfg)}
    out.write_text(json.dumps(data, indent=2, default=str))


def run_world(args) -> int:
    require("sim")
    import cv2
    import numpy as np

    from guidenav.eval.closed_loop.scenario import make_world
    from guidenav.sim.paths import Polyline
    from guidenav.sim.render import TownRenderer

    if args.views < 1:
        raise GuideNavError("--views must be at least 1")
    if not cv2.haveImageWriter(args.out):
        raise GuideNavError(f"--out {args.out}: not an image file name OpenCV can write (use .png)")
    out = claim(args.out, "--out", force=args.force)
    cfg = scenario_from_args(args)
    town, route = make_world(cfg, "preview", args.seed)
    line = Polyline(route.points)
    tiles = []
    with TownRenderer(town, cfg.repeat_conditions, cfg.camera) as renderer:
        for s in np.linspace(0.5, line.length_m - 0.5, args.views):
            p = line.point_at(float(s))
            tiles.append(renderer.render(float(p[0]), float(p[1]), line.heading_at(float(s))))
    cols = 4
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    sheet = np.vstack([np.hstack(tiles[r : r + cols]) for r in range(0, len(tiles), cols)])
    ok, encoded = cv2.imencode(Path(args.out).suffix, cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    if not ok:
        raise GuideNavError(f"cannot encode the contact sheet for {args.out}")
    out.write_bytes(encoded.tobytes())
    print(f"route {route.length_m:.0f} m, {route.turns} turns, {len(town.props)} props -> {args.out}")
    return 0
