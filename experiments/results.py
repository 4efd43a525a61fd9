"""docs/RESULTS.md: the current figures, each with the command that makes it and its one JSON.

A small registry: every result names the command a user runs, the JSON under docs/results/ that
the command wrote, and how that JSON becomes RESULTS.md's lines. RESULTS.md is only ever
rendered from the JSONs, so a figure in it is the figure in its JSON, at the commit the JSON
was stamped with (tests/test_results_doc.py checks both).

    python experiments/results.py              # run every command again (hours on 2 cores), then render
    python experiments/results.py --only NAME  # run one of them, then render
    python experiments/results.py --render     # rewrite docs/RESULTS.md from the JSONs, run nothing
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS_DIR = ROOT / "docs" / "results"
RESULTS_MD = ROOT / "docs" / "RESULTS.md"


@dataclass(frozen=True)
class Result:
    """One current result: what it is, the command that makes its JSON, and its renderer."""

    name: str
    title: str
    about: str  # one or two sentences: what the figure measures, read with the table
    command: str  # as a user types it at the repository root; it writes docs/results/<json>
    json: str  # file name under docs/results/
    render: Callable[[dict], list[str]]
    # For a command that prints its figures instead of writing JSON (the demo): turns its stdout
    # into the JSON payload, which this script then stamps with the commit and writes.
    from_stdout: Callable[[str], dict] | None = None


def stamp(data: dict) -> tuple[str, bool | None] | None:
    """(commit, dirty) of the code that made a JSON, however that JSON's writer recorded it:
    ``guidenav.provenance`` writes ``commit`` and ``dirty`` at the top level (some benches nest
    them in ``commit``), a clean-clone check names the commit it cloned (``clone_of``)."""
    commit = data.get("commit")
    if isinstance(commit, dict):
        return (str(commit["commit"]), commit.get("dirty")) if commit.get("commit") else None
    if isinstance(commit, str) and commit:
        return commit, data.get("dirty")
    if isinstance(data.get("clone_of"), str):
        return data["clone_of"], False
    return None


# --- formatting -----------------------------------------------------------------------------


def table(header: list[str], rows: list[list[object]]) -> list[str]:
    """A markdown table; cells are written as they come (format them before)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return lines


def f(value: object, digits: int = 2) -> str:
    """A number to ``digits`` decimals, or '-' for a missing one."""
    if value is None or isinstance(value, str):
        return "-" if value is None else value
    return f"{value:.{digits}f}"


def pair(values: list[float] | None, digits: int = 3) -> str:
    """A (p50, p95) pair as 'p50 / p95'."""
    return "-" if not values else f"{f(values[0], digits)} / {f(values[1], digits)}"


# --- renderers ------------------------------------------------------------------------------


def render_sim(data: dict) -> list[str]:
    """`guidenav sim eval`: per route and in total, turns, interventions, XTE, route-frame error."""
    header = ["route", "turns ok/total", "distance (m)", "collisions", "interventions",
              "XTE mean / p95 (m)", "along p50 / p95 (m)", "lateral p50 / p95 (m)",
              "heading p50 / p95 (deg)"]
    rows = [[r["route"], f"{r['turns_ok']}/{r['turns']}", f(r["distance_m"], 0), r["collisions"],
             r["interventions"], f"{f(r['xte_mean_m'])} / {f(r['xte_p95_m'])}",
             pair(r["along_err_m"]), pair(r["lateral_err_m"]), pair(r["heading_err_deg"], 2)]
            for r in data["routes"] if r.get("variant", "default") == "default"]
    t = data["total"]
    rf = t["route_frame_error"]
    rows.append([
        "**total**", f"{t['turns_ok']}/{t['turns']} ({100 * t['turn_success_rate']:.0f} %)",
        f(t["distance_m"], 0), t["collisions"],
        f"{t['interventions']} ({t['interventions_per_km']:.2f}/km)",
        f"{f(t['xte_mean_m'])} / {f(t['xte_p95_m'])}", pair(rf["along_m"]), pair(rf["lateral_m"]),
        pair(rf["heading_deg"], 2),
    ])
    w = t["walking"]
    conditions = data["conditions"]
    lines = [f"Split `{data['split']}`, taught {conditions['teach']}, repeated {conditions['repeat']}.", ""]
    lines += table(header, rows)
    lines += ["", (
        f"Curbs: {w['curb_stops']} stops at {w['curbs']} curbs, front to the edge p50 / p95 "
        f"{pair(w['stop_error_m'], 2)} m, {w['entered_without_go']} entered without a go; peak "
        f"deceleration {f(w['peak_decel'])} m/s² and jerk {f(w['peak_jerk'])} m/s³ outside "
        f"emergency stops. Path-blocked stops: {w['path_stops']} ({w['path_emergency_stops']} "
        f"emergency), {w['false_path_stops']} with the corridor clear."
    )]
    return lines


def render_heading(data: dict) -> list[str]:
    """`guidenav eval heading`: error rate and median error per method; the robot's row first."""
    rows = [[("**" + r["method"] + "** (the robot's)") if r["default"] else r["method"], r["pairs"],
             f(100 * r["error_rate"], 2), f(r["median_abs_error_px"], 1)]
            for r in sorted(data["rows"], key=lambda r: not r["default"])]
    tolerance = data["rows"][0]["tolerance_px"]
    return [f"GRIEF Stromovka; an error is a shift off by more than {tolerance:g} px.", "",
            *table(["method", "pairs", "error rate (%)", "median error (px)"], rows)]


def render_pose(data: dict) -> list[str]:
    """`guidenav eval pose`: KITTI excerpts (rotation, direction, scale) and ScanNet (AUC)."""
    def name(r: dict) -> str:
        return ("**" + r["method"] + "** (the robot's)") if r["default"] else r["method"]

    kitti = [[name(r), r["pairs"], f(r["valid_fraction"]), f(r["median_rotation_error_deg"], 3),
              f(r["median_translation_direction_error_deg"], 3), f(r["median_relative_translation_error"], 3)]
             for r in data["rows"] if r["dataset"] == "kitti_odometry_excerpts"]
    scannet = [[name(r), r["pairs"], f(r["auc_at_5"], 3), f(r["auc_at_10"], 3), f(r["auc_at_20"], 3)]
               for r in data["rows"] if r["dataset"] == "scannet_superglue_sample_pairs"]
    return ["KITTI odometry excerpts:", "",
            *table(["method", "pairs", "valid", "rotation err. p50 (deg)", "direction err. p50 (deg)",
                    "abs. t err. / t, p50"], kitti),
            "", "ScanNet pairs (the robot's planar solver does not apply to them):", "",
            *table(["method", "pairs", "AUC@5", "AUC@10", "AUC@20"], scannet)]


def render_vpr(data: dict) -> list[str]:
    """`guidenav eval vpr`: Recall@1/@5 of the default descriptor and filter on each dataset."""
    rows = [[r["dataset"], r["descriptor"], r["filter"], r["odometry"], r["tolerance"],
             f(r["recall_at_1"], 4), f(r["recall_at_5"], 4)]
            for r in data["rows"] if r["default"]]
    return [f"The default descriptor and filter ({len(data['rows'])} rows in the JSON):", "",
            *table(["dataset", "descriptor", "filter", "odometry", "tolerance", "Recall@1", "Recall@5"],
                   rows)]


def render_route_frame(data: dict) -> list[str]:
    """`guidenav eval route-frame`: KITTI, even frames taught, odd frames localized, per estimator."""
    rows = [[r["sequence"], r["mode"], r["frames"], f(r["position_fix_share"]),
             f"{f(r['along_m_p50'], 3)} / {f(r['along_m_p95'], 3)}",
             f"{f(r['lateral_m_p50'], 3)} / {f(r['lateral_m_p95'], 3)}",
             f"{f(r['heading_deg_p50'])} / {f(r['heading_deg_p95'])}"]
            for r in data["rows"]]
    p = data["protocol"]
    return [f"Teach odometry with a {100 * p['distance_error']:g} % scale error and "
            f"{p['yaw_drift_deg_per_m']:g} deg/m of yaw drift; the coarse stage is an oracle.", "",
            *table(["sequence", "estimator", "frames", "position fixes", "along p50 / p95 (m)",
                    "lateral p50 / p95 (m)", "heading p50 / p95 (deg)"], rows)]


def render_wrong_route(data: dict) -> list[str]:
    """`guidenav eval wrong-route`: frames until LOST and arrivals per set of cases, in the
    columns the command prints."""
    from guidenav.eval.wrong_route import COLUMNS

    def cell(value: object) -> str:
        return "-" if value is None else f"{value:g}" if isinstance(value, float) else str(value)

    def label(row: dict) -> str:
        cases = [c["case"] for c in data["cases"] if c["set"] == row["set"]]
        name = cases[0] if len(cases) == 1 else row["set"]  # a set of one case: that case's own name
        return name if row["lost_expected"] or not row["wrong_route"] else f"{name} (must not arrive)"

    rows = [[label(r), *(cell(r[key]) for key, _ in COLUMNS[1:])] for r in data["rows"]]
    false = sum(r["false_arrivals"] for r in data["rows"])
    controls = [r for r in data["rows"] if not r["wrong_route"]]
    worst = max((r["lost_p95"] for r in data["rows"] if r["lost_expected"]), default=None)
    return [
        f"{false} false arrivals; {sum(r['arrivals'] for r in controls)} of "
        f"{sum(r['runs'] for r in controls)} control runs arrive; LOST p95 on the worst set of "
        f"another place: {cell(worst)} frames. \"frames TRACKING\" counts every frame of the set's "
        "runs in which the localizer said TRACKING, after a first LOST too (a second search may "
        "lock again); a LOST p50 / p95 is given only for sets that must go LOST.", "",
        *table([header for _, header in COLUMNS], rows),
    ]


def render_bench_repeat(data: dict) -> list[str]:
    """`bench/repeat.py`: per-stage and end-to-end tick latency, the ratios, the route load."""
    names = {"descriptor": "global descriptor", "localizer": "coarse localizer",
             "pose": "pose (XFeat, matching, PnP, route frame)", "control": "control",
             "total": "**end to end**"}
    lines = [f"{data['scene']}; {data['frames_timed']} frames, runtime {data['runtime']}, "
             f"{data['cpu_count']} CPUs.", ""]
    rows = [[names[k], f(v["p50_ms"]), f(v["p95_ms"])] for k, v in data["stages"].items() if k in names]
    rows += [["extraction alone", f(data["extraction_p50_ms"]), f(data["extraction_p95_ms"])],
             ["network alone", f(data["network_p50_ms"]), f(data["network_p95_ms"])]]
    lines += table(["stage (ms)", "p50", "p95"], rows)
    lines += ["", f"End-to-end p95 over the extraction's p95: {data['tick_over_extraction_p95']:.2f}x; "
              f"over the network's p95: {data['tick_over_network_p95']:.2f}x (the targets are 1.5x "
              "and 25 ms; machines differ, so compare figures of one run)."]
    load = data.get("route_load")
    if load:
        lines += ["", f"Route load ({load['blobs']} blobs, {load['rounds']} rounds each way): p50 "
                  f"{f(load['load_p50_ms_with_checksums'])} ms with checksums verified, "
                  f"{f(load['load_p50_ms_without_checksums'])} ms without; verifying costs "
                  f"{f(load['paired_difference_pct_of_load'])} % (median of the paired differences); "
                  f"{data['checksums_during_ticks']} checksums computed during the ticks."]
    return lines


def render_teach_journal(data: dict) -> list[str]:
    """`guidenav bench teach --journal-only`: the map file's journal, rollback against WAL."""
    j = data["journal"]
    rows = [[label, f(j[mode]["commits_per_s"], 1),
             f"{f(j[mode]['ms_per_commit'])} / {f(j[mode]['ms_per_commit_p95'])}",
             f(j[mode]["teach_fps"], 1)]
            for mode, label in (("rollback", "rollback, synchronous=FULL (the map file's)"),
                                ("wal", "WAL, synchronous=NORMAL"))]
    return [f"Descriptor {j['descriptor']}, {j['rollback']['commits']} commits per mode, "
            f"{j['runs']} runs alternating.", "",
            *table(["journal", "commits/s", "ms per commit (median / p95)", "teach frames/s"], rows),
            "", f"Rollback over WAL: {j['commit_rate_ratio']:.2f}x the commit rate, "
            f"{j['teach_fps_ratio']:.2f}x the teach frames/s."]


def render_demo(data: dict) -> list[str]:
    """`guidenav demo`: the table it printed."""
    return list(data["make_demo"]["table"])


def demo_from_stdout(stdout: str) -> dict:
    """The demo's printed markdown table, as the JSON this script stamps and keeps."""
    lines = [line for line in stdout.splitlines() if line.startswith("|")]
    if len(lines) < 3:
        raise SystemExit("experiments/results.py: guidenav demo printed no table")
    return {"what": "guidenav demo: the table it printed", "command": "guidenav demo",
            "make_demo": {"rc": 0, "table": lines}}


def render_exit_table(data: dict) -> list[str]:
    """`experiments/exit_table.py`: how each way a repeat ends brings the robot to rest."""
    rows = []
    for r in data["runs"]:
        steps = "; ".join(f"{s['from_mps']} -> {s['to_mps']} in {s['dt_s']} s" for s in r["steps"]) or "none"
        rows.append([r["cause"], r["exit"], f(r["peak_speed_mps"]), f"{r['stop_s']:g}",
                     f"{r['decel_mps2']:g}", f"{r['last']['kind']} v={r['last']['v_mps']:g}", steps])
    return [f"The live loop at {data['rate_hz']:g} Hz on null perception, acceleration "
            f"{data['safety']['accel_v']:g} m/s², emergency deceleration "
            f"{data['safety']['stop_decel_v']:g} m/s².", "",
            *table(["exit", "ended as", "from (m/s)", "to zero in (s)", "mean decel. (m/s²)",
                    "last command", "steps"], rows)]


def render_cpu_load(data: dict) -> list[str]:
    """`experiments/exit_table.py`: slow ticks, with and without a busy process per core."""
    rows = [[f"{r['accel_v']:g}", f"{r['tick_s']:g}", r["busy_processes"], f"{r['speed_at_end_mps']:g}",
             r["saw_teeth"], r["problems_said"]] for r in data["runs"]]
    return [f"A saw-tooth is a fall and a rise both above {data['saw_amplitude_mps']:g} m/s.", "",
            *table(["accel. (m/s²)", "slow ticks (s)", "busy processes", "speed at the end (m/s)",
                    "saw-teeth", "problems said"], rows)]


def render_corpus(data: dict) -> list[str]:
    """The bad-input corpus: how many cases fail the project's one-line, exit-2, nothing-lost rule."""
    c = data["count"]
    return table(["cases", "failing", "tracebacks", "exit 1s", "files changed that should not have been",
                  "not exit 2"],
                 [[c["cases"], c["failing"], c["tracebacks"], c["exit_1s"],
                   c["files_changed_that_should_not_have_been"], c["not_exit_2"]]])


def render_damaged(data: dict) -> list[str]:
    """Damaged maps: what `map check` and `repeat` each say, with their exit codes."""
    def said(run: dict) -> str:
        kept = "" if run["file_unchanged"] else " (file changed)"
        return f"{run['exit']}: {run['said']}{kept}".replace("|", "\\|")

    rows = [[r["damage"], said(r["map check"]), said(r["repeat"])] for r in data["rows"]]
    return table(["damage", "`map check`", "`repeat`"], rows)


def render_map_size(data: dict) -> list[str]:
    """`guidenav map info --json`: MB per km of route, and by part."""
    route = data["route"]
    rows = [[part, f(mb)] for part, mb in data["mb_per_km_by_part"].items()]
    rows.append(["**total**", f"**{f(data['mb_per_km'])}**"])
    return [f"Route `{route['name']}`: {route['length_m']:.0f} m, {route['keyframes']} keyframes, "
            f"{route['points']} stored 3D points.", "", *table(["part", "MB/km"], rows)]


SIM = "guidenav sim eval"
EXIT_TABLE = ("python experiments/exit_table.py --json docs/results/safety_exit_table.json "
              "--cpu-json docs/results/safety_cpu_load.json --force")
RESULTS: list[Result] = [
    Result("demo", "The demo", "`make demo`'s table: one simulated route taught at noon and repeated "
           "in the evening with objects moved.", "guidenav demo", "demo.json", render_demo,
           from_stdout=demo_from_stdout),
    Result("map_size", "Map size", "The demo's map as `map info` reports it (run the demo first).",
           "guidenav map info demo_out/routes.gnav demo --json docs/results/map_size.json --force",
           "map_size.json", render_map_size),
    Result("sim_dev_check", "Closed loop, dev split (the structure check)",
           "Two dev-split routes of seed 3, the run that checks a change of structure moved nothing.",
           f"{SIM} --km 0.6 --split dev --seed 3 --json docs/results/sim_dev_check.json --force",
           "sim_dev_check.json", render_sim),
    Result("sim_test_usual", "Closed loop, the former test split, evening with objects moved",
           "The seven 300 m routes of seed 0 of the former test split (now `old-test`, a development "
           "split: they were tuned on; the JSON still names it `test`).",
           f"{SIM} --split old-test --km 2.0 --conditions evening,moved --jobs 2 "
           "--json docs/results/sim_test_usual.json --force", "sim_test_usual.json", render_sim),
    Result("sim_test_second_conditions", "Closed loop, the former test split, the second condition set",
           "Overcast, objects added, 6 pedestrians, exposure x0.6, on the first two routes of the "
           "former test split (now `old-test`).",
           f"{SIM} --split old-test --km 0.6 --conditions overcast,added,pedestrians=6,exposure=0.6 "
           "--jobs 2 --json docs/results/sim_test_second_conditions.json --force",
           "sim_test_second_conditions.json", render_sim),
    Result("sim_test_crossing", "Closed loop, pedestrians crossing, depth camera",
           "One route of the former test split (now `old-test`) with 4 pedestrians along it and 8 "
           "crossing it, depth as a RealSense gives it.",
           f"{SIM} --split old-test --km 0.3 --depth --conditions evening,moved,pedestrians=4,crossing=8 "
           "--json docs/results/sim_test_crossing.json --force", "sim_test_crossing.json", render_sim),
    Result("sim_harsh_before", "Closed loop, the new test split, the harsh set, before issue 31's mechanisms",
           "Four 300 m routes of the new test split (seed 0) in the `harsh` set (a walking robot's camera, "
           "noise, motion blur, exposure x0.6, crossing and non-yielding pedestrians, props near the "
           "corridor, objects moved and added, the trainer's marks by hand, depth), the PnP's tilt pinned "
           "level as before issue 31, at 56890a2: the table issue 31 starts from. Test run 1 of "
           "docs/TEST_SPLIT.md.",
           f"{SIM} --split test --seed 0 --km 1.0 --conditions-set harsh "
           "--set measurement.pnp.tilt_sigma_deg=0 --jobs 2 "
           "--json docs/results/sim_harsh_before.json --force",
           "sim_harsh_before.json", render_sim),
    Result("eval_route_frame", "Route-frame localization on KITTI",
           "Even frames taught, odd frames localized: the PnP estimator against the two-view one and "
           "odometry alone.", "guidenav eval route-frame --json docs/results/eval_route_frame.json --force",
           "eval_route_frame.json", render_route_frame),
    Result("eval_heading", "Heading", "The image shift between sessions, every method.",
           "guidenav eval heading --json docs/results/eval_heading.json --force", "eval_heading.json",
           render_heading),
    Result("eval_pose", "Relative pose", "Relative pose on KITTI excerpts and ScanNet pairs, every method.",
           "guidenav eval pose --json docs/results/eval_pose.json --force", "eval_pose.json", render_pose),
    Result("eval_vpr", "Place recognition", "Recall of the coarse stage's place on Nordland and a corridor.",
           "guidenav eval vpr --json docs/results/eval_vpr.json --force", "eval_vpr.json", render_vpr),
    Result("eval_wrong_route", "The wrong route, and the right one walked backwards or from its goal",
           "Maps of one place played with frames of another (real images and simulated towns), "
           "the right route's own frames as controls, and the right route reversed, from its goal "
           "and standing at it, which must never arrive.",
           "guidenav eval wrong-route --json docs/results/eval_wrong_route.json --force",
           "eval_wrong_route.json", render_wrong_route),
    Result("bench_repeat", "Latency of one repeat tick, and the route load",
           "The repeat loop on a simulated 60 m route at 320x240, every stage.",
           "python bench/repeat.py --runtimes onnx --load-rounds 100 --json docs/results/bench_repeat.json "
           "--force", "bench_repeat.json", render_bench_repeat),
    Result("bench_teach", "The map file's journal",
           "What committing every keyframe durably costs a teach.",
           "guidenav bench teach --journal-only --json docs/results/bench_teach.json --force",
           "bench_teach.json", render_teach_journal),
    Result("exit_table", "How a repeat ends: to a stand, never a step",
           "Each way a repeat ends or stops, once at speed; the rules are in `docs/SAFETY.md`.",
           EXIT_TABLE, "safety_exit_table.json", render_exit_table),
    Result("cpu_load", "Slow ticks under CPU load",
           "Every tick slowed on purpose, with and without a spinning process per core.",
           EXIT_TABLE, "safety_cpu_load.json", render_cpu_load),
    Result("bad_input_corpus", "Bad inputs",
           "Every bad input of the corpus, run through the CLI: each must end in one line and exit 2, "
           "with no traceback and no file changed.",
           "GUIDENAV_CORPUS_JSON=docs/results/bad_input_corpus.json python -m pytest -q "
           "tests/test_bad_input_corpus.py -k count", "bad_input_corpus.json", render_corpus),
    Result("damaged_maps", "Damaged maps", "Each kind of damage made from a sound map; both commands must "
           "refuse it in one line with exit 2 and leave the file unchanged.",
           "GUIDENAV_DAMAGE_JSON=docs/results/damaged_map_table.json python -m pytest -q "
           "tests/mapping/test_damaged_maps.py -k every_kind", "damaged_map_table.json", render_damaged),
]
BY_NAME = {r.name: r for r in RESULTS}


def load(result: Result) -> dict:
    return json.loads((RESULTS_DIR / result.json).read_text())


def render_markdown() -> str:
    """RESULTS.md, from the JSONs alone."""
    lines = [
        "# Results",
        "",
        "The current figures, one section per result. Each names the command that makes it, its JSON",
        "in `docs/results/`, and the commit of the code that wrote that JSON (\"dirty\": files differed",
        "from that commit). `python experiments/results.py --only NAME` runs a command again;",
        "`--render` rewrites this page from the JSONs. Do not edit this page by hand:",
        "`tests/test_results_doc.py` fails when it differs from its JSONs. These are a 2-core CPU's",
        "and the simulator's figures, not a robot's; the timings differ from machine to machine.",
        "The real-data evaluations read their datasets from `$GUIDENAV_DATA` (`docs/REAL_DATA.md`).",
        "",
        "| result | command | JSON | commit |",
        "|---|---|---|---|",
    ]
    for r in RESULTS:
        lines.append(f"| [{r.title}](#{r.name}) | `{r.command}` | `{r.json}` | {commit_label(load(r))} |")
    for r in RESULTS:
        data = load(r)
        lines += ["", f'<a id="{r.name}"></a>', f"## {r.title}", "", r.about, "",
                  f"`{r.command}` (`docs/results/{r.json}`, at {commit_label(data)})", ""]
        lines += r.render(data)
    return "\n".join(lines) + "\n"


def commit_label(data: dict) -> str:
    found = stamp(data)
    if found is None:
        return "no commit stamp"
    commit, dirty = found
    return commit[:7] + (", dirty" if dirty else "")


def regenerate(result: Result, done: set[str]) -> None:
    """Run the result's command (once per command in this invocation) from the repository root,
    with this interpreter's ``bin`` first on PATH, so ``python`` and ``guidenav`` are this install's."""
    if result.command in done:
        return
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    started = time.perf_counter()
    print(f"results: {result.name}: {result.command}", file=sys.stderr, flush=True)
    if result.from_stdout is None:
        subprocess.run(result.command, shell=True, cwd=ROOT, env=env, check=True)
    else:
        with tempfile.TemporaryDirectory(prefix="guidenav-results-") as tmp:
            log = Path(tmp) / "stdout"
            with log.open("w") as out:
                subprocess.run(result.command, shell=True, cwd=ROOT, env=env, check=True, stdout=out)
            from guidenav.provenance import source_commit

            payload = {**result.from_stdout(log.read_text()), **source_commit()}
        (RESULTS_DIR / result.json).write_text(json.dumps(payload, indent=2) + "\n")
    done.add(result.command)
    print(f"results: {result.name}: done in {time.perf_counter() - started:.0f} s", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="experiments/results.py", description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--only", choices=list(BY_NAME), help="run this result's command only")
    mode.add_argument("--render", action="store_true", help="rewrite docs/RESULTS.md only, run nothing")
    args = parser.parse_args(argv)
    if not args.render:
        chosen = [BY_NAME[args.only]] if args.only else RESULTS
        done: set[str] = set()
        for i, result in enumerate(chosen, start=1):
            print(f"results: [{i}/{len(chosen)}]", file=sys.stderr, end=" ")
            try:
                regenerate(result, done)
            except subprocess.CalledProcessError as exc:
                print(f"experiments/results.py: {result.name}: the command exited {exc.returncode}",
                      file=sys.stderr)
                return 2
    RESULTS_MD.write_text(render_markdown())
    print(f"results: wrote {RESULTS_MD.relative_to(ROOT)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
