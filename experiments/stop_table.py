"""The stop table: peak deceleration and jerk of each stop cause, from walking pace.

``python experiments/stop_table.py [--json OUT]`` runs every cause of
``guidenav.eval.stop_runs`` once (the safety layer and driver every repeat sends through, at
the controller's rate; ``close`` on the real clock), prints the markdown table and writes it as
JSON (default /tmp/wt35b/out/stop_table.json). A few seconds on one core.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

from guidenav.control.safety import SafetyConfig
from guidenav.control.speed_profile import SpeedProfileConfig
from guidenav.eval.stop_runs import CAUSES, RATE_HZ, StopRun, run_stop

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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="experiments/stop_table.py", description=__doc__.splitlines()[0])
    parser.add_argument("--json", default="/tmp/wt35b/out/stop_table.json", help="write the table here")
    args = parser.parse_args(argv)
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
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    print(markdown(runs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
