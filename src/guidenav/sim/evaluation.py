"""Closed-loop evaluation over many simulated routes, with ablations run on the same teach recordings.

Every route gets its own town (seeded), one teach run (recorded once, taught into one map
file), and one repeat per variant. Ablations change exactly one thing against the default:

- ``selector=distance``: keyframes every metre / 15 deg instead of the adaptive selector
  (the same bag is taught a second time);
- ``filter=...``: another localizer mode than the default (e.g. PlaceNav's reference filter,
  or no temporal filter at all where that mode is registered);
- ``translation=unit``: the paper's unit-length translation instead of a metric one.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from guidenav.config import dataclass_from_dict, merge
from guidenav.errors import GuideNavError
from guidenav.localization.bayes_filter import FILTERS
from guidenav.localization.localizer import LocalizerConfig
from guidenav.runtime.pipeline import settings_from_dict
from guidenav.sim.metrics import RouteResult, summarise
from guidenav.sim.scenario import ScenarioConfig, repeat_route, teach_route

# Filter modes tried as the "filter off / other filter" ablation, in order of preference.
NO_FILTER_MODES = ("none", "single", "single_frame")


@dataclass(frozen=True)
class Variant:
    name: str
    selector: str | None = None  # teach the bag again with this selector
    overrides: dict[str, Any] = field(default_factory=dict)  # RepeatSettings overrides


def default_variants(base_overrides: dict[str, Any]) -> list[Variant]:
    """The ablations the issue asks for, each one change against the default configuration."""
    default_filter = dataclass_from_dict(LocalizerConfig, base_overrides.get("localizer", {})).filter
    others = [m for m in NO_FILTER_MODES if m in FILTERS.names()]
    other = others[0] if others else next((m for m in FILTERS.names() if m != default_filter), None)
    variants = [Variant("selector=distance", selector="distance")]
    if other is not None:
        variants.append(Variant(f"filter={other}", overrides={"localizer": {"filter": other}}))
    # The paper's pose: unit-length translation, straight to the subgoal (no chaining through
    # a nearer keyframe by teach odometry, which would make it metric again).
    variants.append(
        Variant(
            "translation=unit",
            overrides={"pose": {"scale_sources": []}, "pipeline": {"chain_through_anchor": False}},
        )
    )
    return variants


@dataclass
class EvalRun:
    results: dict[str, list[RouteResult]]  # by variant; "default" first


def evaluate(
    cfg: ScenarioConfig,
    *,
    km: float,
    seed: int,
    base_overrides: dict[str, Any],
    ablations: bool,
    ablation_routes: int,
    work_dir: Path | None = None,
    progress: bool = True,
    on_route: Callable[[EvalRun], None] | None = None,
) -> EvalRun:
    """Teach and repeat ``km`` of routes; ``on_route`` gets the partial results after each route,
    so an evaluation that runs for an hour leaves its figures behind as it goes."""
    if km <= 0:
        raise GuideNavError("--km must be positive")
    n_routes = max(1, math.ceil(km * 1000.0 / cfg.route_length_m - 1e-9))
    variants = default_variants(base_overrides) if ablations else []
    base = settings_from_dict(base_overrides)
    for v in variants:  # fail on a bad ablation setting before an hour of simulation
        settings_from_dict(merge(base_overrides, v.overrides))
    run = EvalRun({"default": [], **{v.name: [] for v in variants}})
    n_ablated = min(ablation_routes, n_routes) if variants else 0
    total = n_routes + n_ablated * len(variants)
    bar = tqdm(total=total, unit="run", desc="sim eval", file=sys.stderr, disable=not progress)
    with tempfile.TemporaryDirectory(prefix="guidenav-sim-") as tmp:
        root = work_dir or Path(tmp)
        for k in range(n_routes):
            name = f"route{k + 1:02d}"
            rseed = seed * 1000 + k
            ablate = k < n_ablated
            extra = tuple(sorted({v.selector for v in variants if v.selector})) if ablate else ()
            bar.set_postfix_str(f"{name}: teach")
            taught, extra_maps = teach_route(
                cfg, root / name, name, rseed, progress=False, extra_selectors=extra
            )
            bar.set_postfix_str(f"{name}: repeat")
            log, topo, town = repeat_route(cfg, taught, base, rseed, progress=False)
            run.results["default"].append(summarise(log, "default", cfg.closed_loop))
            bar.update(1)
            for v in variants if ablate else []:
                bar.set_postfix_str(f"{name}: {v.name}")
                target = extra_maps[v.selector] if v.selector else taught
                vlog, _, _ = repeat_route(
                    cfg, target, settings_from_dict(merge(base_overrides, v.overrides)), rseed, progress=False
                )
                run.results[v.name].append(summarise(vlog, v.name, cfg.closed_loop))
                bar.update(1)
            if on_route is not None:
                on_route(run)
    bar.close()
    return run


def results_json(run: EvalRun, cfg: ScenarioConfig) -> dict:
    from guidenav.sim.metrics import totals

    keys = (
        "route",
        "turns_ok",
        "turns",
        "distance_m",
        "collisions",
        "interventions",
        "time_s",
        "xte_mean_m",
        "xte_p95_m",
    )

    def rows(results: list[RouteResult]) -> list[dict]:
        return [
            {**{k: getattr(r, k) for k in keys}, **{k: v for k, v in r.as_json().items() if k not in keys}}
            for r in results
        ]

    default = run.results["default"]
    return {
        "routes": rows(default),
        "total": totals(default),
        "conditions": {"teach": cfg.teach_conditions.label, "repeat": cfg.repeat_conditions.label},
        "ablations": {
            name: {"routes": rows(res), "total": totals(res)}
            for name, res in run.results.items()
            if name != "default"
        },
        "ablation_baseline": totals(
            default[: max((len(r) for n, r in run.results.items() if n != "default"), default=0)]
        ),
        "config": dataclasses.asdict(cfg),
    }
