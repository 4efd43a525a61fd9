"""One simulated route end to end: build the town, teach it as a real robot would, repeat it closed-loop.

Teaching goes through the product's own path: the scripted trainer records an MCAP bag, and
the map is built from ``bag:PATH#/camera/image_raw`` by ``guidenav.teach.run.teach``
with the source opened by ``open_source``, exactly as ``guidenav teach`` does. Repeat builds
its pipeline with ``build_pipeline`` from the map file, as ``guidenav repeat`` does.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from guidenav.config import Choice, choice, dataclass_from_dict, parse_overrides
from guidenav.errors import GuideNavError
from guidenav.eval.closed_loop.loop import RepeatLog, SimRobotLink, run_closed_loop
from guidenav.eval.closed_loop.rules import ClosedLoopConfig
from guidenav.eval.closed_loop.truth import keyframe_positions
from guidenav.mapping.store import MapStore
from guidenav.mapping.topomap import TopoMap
from guidenav.perception.descriptors import DEFAULT_DESCRIPTOR, DESCRIPTORS
from guidenav.recording.bag_writer import RECORD_IMAGE_TOPIC, RECORD_ODOM_TOPIC
from guidenav.repeat.build import RepeatSettings, build_pipeline
from guidenav.sim.condition_sets import CONDITION_SETS, resolve_conditions
from guidenav.sim.conditions import Conditions, change_objects, parse_conditions
from guidenav.sim.curbs import curb_edges
from guidenav.sim.render import CameraConfig
from guidenav.sim.robot import RobotConfig
from guidenav.sim.trainer import TeachRun, TrainerConfig, hand_marked, record_teach
from guidenav.sim.world import Route, Town, TownConfig, generate_town, plan_route, without_props_near
from guidenav.sources import open_source
from guidenav.teach.marks import backdated
from guidenav.teach.run import TeachConfig, TeachResult, teach, teach_config
from guidenav.teach.selection import DEFAULT_SELECTOR, SELECTORS

CLEAR_KINDS = ("car", "bin", "bench", "pole", "tree")


@dataclass(frozen=True)
class ScenarioConfig:
    town: TownConfig = field(default_factory=TownConfig)
    route_length_m: float = 300.0
    min_turns: int = 6
    corridor_clearance_m: float = 1.0  # removable props kept at least this far from the route line
    camera: CameraConfig = field(default_factory=CameraConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    closed_loop: ClosedLoopConfig = field(default_factory=ClosedLoopConfig)
    teach_conditions: Conditions = field(default_factory=Conditions)
    repeat_conditions: Conditions = field(default_factory=Conditions)
    conditions_set: str = ""  # the named set (sim.condition_sets) both came from; "": given knob by knob
    selector: Choice = choice(SELECTORS, DEFAULT_SELECTOR)
    descriptor: Choice = choice(DESCRIPTORS, DEFAULT_DESCRIPTOR)
    mark_curbs: bool = True  # the trainer marks every curb the route steps off at (sim.curbs)
    # the map's teach settings (``guidenav teach --set``): a repeat setting that must match the
    # map, such as the pose stage's features, is only measurable with the teach set to match
    teach: TeachConfig = field(default_factory=TeachConfig)


@dataclass(frozen=True)
class TaughtRoute:
    town: Town  # as taught
    route: Route
    teach_run: TeachRun
    map_path: Path
    route_name: str
    teach_result: TeachResult


def make_world(cfg: ScenarioConfig, name: str, seed: int) -> tuple[Town, Route]:
    town = generate_town(dataclasses.replace(cfg.town, seed=seed))
    route = plan_route(town, name, cfg.route_length_m, cfg.min_turns, seed=seed)
    return without_props_near(town, route, CLEAR_KINDS, cfg.corridor_clearance_m), route


def teach_from_bag(
    bag: Path,
    map_path: Path,
    route_name: str,
    selector: Choice,
    descriptor: Choice,
    progress: bool,
    config: TeachConfig | None = None,
) -> TeachResult:
    """``guidenav teach bag:BAG#/camera/image_raw --odom-topic /odom``, called as a library."""
    spec = f"bag:{bag}#{RECORD_IMAGE_TOPIC}"
    with open_source(spec, odom_topic=RECORD_ODOM_TOPIC) as source, MapStore(map_path, create=True) as store:
        return teach(
            source,
            DESCRIPTORS.build(descriptor),
            SELECTORS.build(selector),
            store,
            route_name,
            config=config,
            source_spec=spec,
            overwrite=True,
            progress=progress,
        )


def teach_route(
    cfg: ScenarioConfig,
    work_dir: Path,
    name: str,
    seed: int,
    progress: bool = True,
    extra_selectors: tuple[str, ...] = (),
) -> tuple[TaughtRoute, dict[str, TaughtRoute]]:
    """Record the teach run once and build the map; ``extra_selectors`` teach the same bag again."""
    town, route = make_world(cfg, name, seed)
    work_dir.mkdir(parents=True, exist_ok=True)
    bag = work_dir / f"{name}_teach"
    if bag.exists():
        shutil.rmtree(bag)
    run = record_teach(
        town,
        route,
        bag,
        conditions=cfg.teach_conditions,
        camera=cfg.camera,
        robot_config=cfg.robot,
        config=cfg.trainer,
        seed=seed,
        progress=progress,
    )
    map_path = work_dir / "routes.gnav"
    result = teach_from_bag(bag, map_path, name, cfg.selector, cfg.descriptor, progress, cfg.teach)
    if cfg.mark_curbs:
        reaction = mark_reaction(cfg)
        backdate_s = cfg.teach.mark_reaction_s
        mark_curbs(map_path, name, town, run, cfg.robot.footprint_radius_m, reaction, seed, backdate_s)
    main = TaughtRoute(town, route, run, map_path, name, result)
    extra = {}
    for sel in extra_selectors:
        rname = f"{name}-{sel}"
        res = teach_from_bag(bag, map_path, rname, Choice(sel), cfg.descriptor, progress, cfg.teach)
        extra[sel] = TaughtRoute(town, route, run, map_path, rname, res)
    return main, extra


def mark_reaction(cfg: ScenarioConfig) -> tuple[float, float] | None:
    """The trainer's reaction time range when it marks by hand (``handmarks`` in the teach or the
    repeat conditions: the marks are the teach run's either way); None: marks at the truth."""
    by_hand = cfg.teach_conditions.hand_marks or cfg.repeat_conditions.hand_marks
    return cfg.trainer.mark_reaction_s if by_hand else None


def curb_marks(
    town: Town,
    run: TeachRun,
    front_m: float,
    reaction_s: tuple[float, float] | None,
    seed: int,
    backdate_s: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Where the trainer's mark of each curb the teach run stepped off at is placed (arc length of
    the robot's centre; at the truth, its front is at the edge), and how late each key press came
    (s). With ``reaction_s`` the trainer marks by hand: each press comes a reaction time late
    (``sim.trainer.hand_marked``), and the teach places the mark where the robot was
    ``backdate_s`` before the press, as ``guidenav teach`` does (``teach.marks.backdated``, its
    ``mark_reaction_s``). Without, the marks are at the simulator's ground truth."""
    stands = curb_edges(town.config, run.path) - front_m
    if reaction_s is None:
        return stands, np.zeros(len(stands))
    pressed, delays = hand_marked(run, stands, reaction_s, np.random.default_rng([seed, 2]))
    placed = [backdated(run.times_s, run.arc_m, float(t), backdate_s) for t in pressed]
    return np.array(placed, np.float64), delays


def mark_curbs(
    map_path: Path,
    route_name: str,
    town: Town,
    run: TeachRun,
    front_m: float,
    reaction_s: tuple[float, float] | None = None,
    seed: int = 0,
    backdate_s: float = 0.0,
) -> int:
    """Mark each curb as a ``curb`` landmark where the trainer marked it (``curb_marks``): on the
    nearest keyframe, ``at_m`` from it. The closed loop judges the stops against the true edges
    either way. Returns how many were marked."""
    stands, delays = curb_marks(town, run, front_m, reaction_s, seed, backdate_s)
    with MapStore(map_path) as store:
        topomap = store.load_route(route_name)
        keyframe_s = keyframe_positions(topomap, run)
        for stand, delay in zip(stands, delays, strict=True):
            nearest = int(np.argmin(np.abs(keyframe_s - stand)))
            at_m = float(stand) - float(keyframe_s[nearest])
            by = "simulator ground truth"
            if reaction_s:
                by = f"trainer's key, {delay:.2f} s late, placed {backdate_s:.2f} s before it"
            note = f"curb edge ({by})"
            store.annotate(route_name, nearest, "curb", note=note, at_m=at_m)
    return len(stands)


def load_topomap(taught: TaughtRoute) -> TopoMap:
    with MapStore(taught.map_path) as store:
        return store.load_route(taught.route_name)


def repeat_route(
    cfg: ScenarioConfig, taught: TaughtRoute, settings: RepeatSettings, seed: int, progress: bool = True
) -> tuple[RepeatLog, TopoMap, Town]:
    """Repeat ``taught`` under ``cfg.repeat_conditions`` with the product's pipeline."""
    town = change_objects(
        taught.town, taught.route, cfg.repeat_conditions, seed + 101, cfg.corridor_clearance_m
    )
    topomap = load_topomap(taught)

    def make(link: SimRobotLink):
        return build_pipeline(taught.map_path, taught.route_name, settings, robot=link, progress=progress)

    log = run_closed_loop(
        town,
        taught.teach_run,
        topomap,
        make,
        conditions=cfg.repeat_conditions,
        camera=cfg.camera,
        robot_config=cfg.robot,
        config=cfg.closed_loop,
        seed=seed,
        progress=progress,
    )
    return log, topomap, town


SIMULATOR_SECTIONS = {"camera": CameraConfig, "robot": RobotConfig, "trainer": TrainerConfig}


def simulator_settings(pairs: list[str]) -> dict[str, Any]:
    """``sim eval --sim-set`` as the scenario's camera, robot and trainer configs (only those
    named); an unknown section or key is a one-line error."""
    data = parse_overrides(pairs, "--sim-set")
    unknown = sorted(set(data) - set(SIMULATOR_SECTIONS))
    if unknown:
        known = ", ".join(SIMULATOR_SECTIONS)
        raise GuideNavError(f"--sim-set: unknown section(s) {', '.join(unknown)}; known: {known}")
    return {
        name: dataclass_from_dict(cls, data[name], where=f"--sim-set {name}")
        for name, cls in SIMULATOR_SECTIONS.items()
        if name in data
    }


def scenario_from_args(args) -> ScenarioConfig:
    """The scenario of ``sim eval``'s options (route length, turns, conditions, optional xte limit
    and start offset), so every command that rebuilds one of its routes builds the same one."""
    if args.route_length < 20:
        raise GuideNavError("--route-length must be at least 20 m")
    if args.turns < 0:
        raise GuideNavError("--turns must be >= 0")
    set_name = getattr(args, "conditions_set", None)  # sim eval's options are absent unless given
    teach_text, repeat_text = resolve_conditions(
        set_name, getattr(args, "teach_conditions", None), getattr(args, "conditions", None)
    )
    cfg = ScenarioConfig(
        route_length_m=args.route_length,
        min_turns=args.turns,
        teach_conditions=parse_conditions(teach_text),
        repeat_conditions=parse_conditions(repeat_text),
        conditions_set=set_name or "",
        # the global descriptor and the keyframe selector are the scenario's own, not teach settings
        teach=teach_config(parse_overrides(getattr(args, "teach_set", []), "--teach-set")),
        **simulator_settings(getattr(args, "sim_set", [])),
    )
    if getattr(args, "xte_limit", None) is not None:
        if args.xte_limit <= 0:
            raise GuideNavError("--xte-limit must be positive")
        cfg = dataclasses.replace(
            cfg, closed_loop=dataclasses.replace(cfg.closed_loop, xte_limit_m=args.xte_limit)
        )
    if getattr(args, "depth", False) or (set_name is not None and CONDITION_SETS[set_name].depth):
        cfg = dataclasses.replace(cfg, camera=dataclasses.replace(cfg.camera, depth=True))
    if getattr(args, "start_lateral", None) is not None:
        if not (math.isfinite(args.start_lateral) and math.isfinite(args.start_yaw)):
            raise GuideNavError("--start-lateral and --start-yaw must be numbers")
        if abs(args.start_lateral) > 0.7 or abs(args.start_yaw) > 45:
            raise GuideNavError("--start-lateral must lie within 0.7 m and --start-yaw within 45 deg")
        cfg = dataclasses.replace(
            cfg,
            closed_loop=dataclasses.replace(
                cfg.closed_loop, start_lateral_m=args.start_lateral, start_yaw_deg=args.start_yaw
            ),
        )
    return cfg
