"""The stop table: peak deceleration and jerk of each stop cause, from walking pace.

``python experiments/stop_table.py [--json OUT] [--no-sim]`` runs every cause of
``guidenav.eval.stop_runs`` once (the safety layer and driver every repeat sends through, at
the controller's rate; ``close`` on the real clock), then one short closed-loop route of the
simulator (teach, then repeat through the product's pipeline, its curbs waited at for the
traveller's go), whose ticks it splits by the reason of each command; prints both tables and
writes them as JSON (default /tmp/wt35b/out/stop_table.json). A few minutes on one core.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import asdict
from pathlib import Path

import numpy as np

from guidenav.control.safety import EMERGENCY_STOPS, SafetyConfig
from guidenav.control.speed_profile import SpeedProfileConfig
from guidenav.eval.stop_runs import CAUSES, RATE_HZ, StopRun, peaks_by_reason, run_stop
from guidenav.output_paths import add_force_flag, claim_for_script
from guidenav.provenance import write_json

DECEL_LIMIT, JERK_LIMIT = 0.5, 1.0  # m/s^2, m/s^3: the README's promise for every stop


def markdown(runs: list[StopRun]) -> str:
    lines = [
        "| cause | from (m/s) | to rest in (s) | peak decel. (m/s²) | peak jerk (m/s³) | within limits | "
        "command reasons |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        within = r.peak_decel_mps2 <= DECEL_LIMIT + 0.01 and r.peak_jerk_mps3 <= JERK_LIMIT
        verdict = "yes" if within else ("no (emergency: allowed)" if r.emergency else "**no**")
        reasons = ", ".join(r.reasons[:3]) + (", …" if len(r.reasons) > 3 else "")
        lines.append(
            f"| {r.cause} | {r.from_mps:g} | {r.stop_s:g} | {r.peak_decel_mps2:g} | {r.peak_jerk_mps3:g} "
            f"| {verdict} | {reasons} |"
        )
    return "\n".join(lines)


def closed_loop(seed: int = 3) -> dict:
    """Peaks per command reason on a 60 m simulated route with two turns (and its curbs)."""
    from guidenav.eval.closed_loop.scenario import ScenarioConfig, repeat_route, teach_route
    from guidenav.repeat.build import RepeatSettings
    from guidenav.sim.world import TownConfig

    cfg = ScenarioConfig(town=TownConfig(blocks=4, block_m=12.0), route_length_m=60.0, min_turns=2)
    with tempfile.TemporaryDirectory(prefix="stop_table_") as work:
        taught, _ = teach_route(cfg, Path(work), "stops", seed=seed, progress=False)
        log, _, _ = repeat_route(cfg, taught, RepeatSettings(), seed=seed, progress=False)
    t, v = np.asarray(log.ticks["t"], float), np.asarray(log.ticks["v"], float)
    return {
        "route_m": cfg.route_length_m,
        "seed": seed,
        "ticks": len(t),
        "completed": log.completed,
        "interventions": len(log.interventions),
        "curbs": len(log.curb_s),
        "by_reason": peaks_by_reason(t, v, [str(r) for r in log.ticks["reason"]]),
    }


def sim_markdown(sim: dict) -> str:
    lines = [
        f"closed loop, {sim['route_m']:g} m route (seed {sim['seed']}, {sim['curbs']} curbs, "
        f"{sim['interventions']} interventions, completed: {sim['completed']})",
        "",
        "| command reason | ticks | peak decel. (m/s²) | peak jerk (m/s³) | within limits |",
        "|---|---|---|---|---|",
    ]
    for reason, row in sorted(sim["by_reason"].items()):
        within = row["peak_decel_mps2"] <= DECEL_LIMIT + 0.01 and row["peak_jerk_mps3"] <= JERK_LIMIT
        verdict = "yes" if within else ("no (emergency: allowed)" if reason in EMERGENCY_STOPS else "**no**")
        figures = f"{row['ticks']} | {row['peak_decel_mps2']:g} | {row['peak_jerk_mps3']:g}"
        lines.append(f"| {reason} | {figures} | {verdict} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="experiments/stop_table.py", description=__doc__.splitlines()[0])
    parser.add_argument("--json", default="/tmp/wt35b/out/stop_table.json", help="write the table here")
    parser.add_argument("--no-sim", action="store_true", help="leave out the closed-loop route")
    add_force_flag(parser)
    args = parser.parse_args(argv)
    out = claim_for_script(parser.prog, args.json, "--json", force=args.force)
    runs = [run_stop(cause) for cause in CAUSES]
    profile, safety = SpeedProfileConfig(), SafetyConfig()
    payload = {
        "what": "each stop cause once from walking pace, through the safety layer and driver at the "
        "controller's rate (experiments/stop_table.py, guidenav.eval.stop_runs)",
        "rate_hz": RATE_HZ,
        "limits": {"decel_mps2": DECEL_LIMIT, "jerk_mps3": JERK_LIMIT},
        "profile": {
            "decel_max": profile.decel_max,
            "jerk": profile.jerk,
            "stop_decel_v": safety.stop_decel_v,
        },
        "runs": [asdict(r) for r in runs],
    }
    if not args.no_sim:
        payload["closed_loop"] = closed_loop()
    write_json(out, payload)
    print(markdown(runs))
    if "closed_loop" in payload:
        print()
        print(sim_markdown(payload["closed_loop"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
