"""``guidenav eval heading``: image-shift heading on GRIEF stromovka, every ordered session pair.

Every method runs on the same pairs in the same run. The default row is what the robot runs: the
route frame's heading measurement (``measurement_heading``) over the pose stage's own features,
all built from ``RepeatSettings`` (XFeat at the pose stage's keypoint count, the heading's own
mutual-NN matcher, the 2-D shift consensus). Two rows put the pose stage's matcher (its 0.82
similarity floor) in its place, which is what the robot ran before. Beside it: XFeat at 4096 keypoints with an
open matcher, the BearNav/GRIEF histogram vote and a plain median over the same XFeat matches,
XFeat + LighterGlue, and ORB with the histogram vote. The error rate counts pairs whose shift
is off by more than 35 px (the GRIEF journal paper's tolerance); invalid estimates count as errors.
Matchers that are symmetric by construction (mutual NN) match each unordered pair once and
the estimate is run in both directions; LighterGlue is matched once per unordered pair too,
to fit the 10-minute budget, which the table says.

The degradation curve (``--degrade``, ``eval.degradations``): the default row's method again with
the query image of each ordered pair (the second, the live one) made worse at the simulator's
levels, the taught one untouched. Every degraded image needs its own features, so these rows
take ``--degrade-sessions`` query sessions per place, drawn once with a fixed seed, each against
the other 11 sessions as taught; their ``none`` row is the undegraded method on the same pairs.
GRIEF gives no intrinsics: the blur takes the simulator's field of view (70 degrees) across
the width.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from guidenav.arguments import add_parser, number_option
from guidenav.data_root import FROM_ENV, data_root
from guidenav.eval.degradations import (
    DEFAULT_LEVELS,
    Degradation,
    degrade,
    fx_like_simulator,
    parse_degradations,
)
from guidenav.eval.pose_datasets import GRIEF, GriefPlace, load_grief, read_rgb
from guidenav.eval.pose_report import dataset_dir, markdown_table
from guidenav.localization.fine.route_measurement import measurement_heading
from guidenav.output_paths import add_force_flag, claim
from guidenav.perception.features import LocalFeatures, create_extractor, create_matcher
from guidenav.perception.heading import HeadingConfig, HeadingEstimator
from guidenav.perception.relative_pose import pose_features, pose_matcher
from guidenav.progress import progress_bar
from guidenav.provenance import write_json
from guidenav.repeat.build import RepeatSettings

TOLERANCE_PX = 35.0
DEGRADE_SESSIONS = 4  # query sessions per place in the degraded rows
SESSION_SEED = 0

# RAS 2017 ("Image features for visual teach-and-repeat navigation in changing environments"),
# Planetarium table, on this 5-place x 12-month layout: detector/descriptor -> error rate.
PUBLISHED = [("SpG/CNN", 0.0), ("STAR/GRIEF", 0.006), ("ORB/ORB", 0.097), ("SIFT/SIFT", 0.252)]


@dataclass(frozen=True)
class HeadingMethod:
    name: str
    features: str  # key into the per-image feature sets below
    matcher: str
    vote: str
    default: bool = False


METHODS = (
    HeadingMethod(
        "runtime (pose-stage features, heading matcher, shift2d)", "runtime", "runtime", "shift2d", True
    ),
    HeadingMethod("xfeat+mnn+shift2d", "xfeat", "mnn", "shift2d"),
    # the pose stage's matcher in the heading's place: its similarity floor is what costs
    HeadingMethod(
        "runtime features + the pose stage's matcher (0.82), shift2d", "runtime", "pose", "shift2d"
    ),
    HeadingMethod("xfeat 4096 + the pose stage's matcher (0.82), shift2d", "xfeat", "pose", "shift2d"),
    # the same network on torch instead of the default ONNX Runtime, same decoding
    HeadingMethod("xfeat_torch+mnn+shift2d", "xfeat_torch", "mnn", "shift2d"),
    HeadingMethod("xfeat+mnn+histogram (BearNav vote)", "xfeat", "mnn", "histogram"),
    HeadingMethod("xfeat+mnn+median", "xfeat", "mnn", "median"),
    HeadingMethod("xfeat+lighterglue+shift2d", "xfeat_lg", "lighterglue", "shift2d"),
    HeadingMethod("orb+mnn+histogram (BearNav vote)", "orb", "mnn", "histogram"),
    HeadingMethod("orb+mnn+shift2d", "orb", "mnn", "shift2d"),
)


def _top(features: LocalFeatures, k: int) -> LocalFeatures:
    """The k best-scored keypoints (XFeat returns them sorted by score)."""
    return LocalFeatures(
        features.keypoints[:k], features.descriptors[:k], features.scores[:k], features.image_size
    )


def runtime_heading(settings: RepeatSettings | None = None) -> HeadingEstimator:
    """The robot's heading measurement, built as the pipeline builds it (the default row)."""
    settings = settings or RepeatSettings()
    extractor, _ = pose_features(settings.pose)
    return measurement_heading(settings.measurement, extractor)


@dataclass(frozen=True)
class HeadingRun:
    rows: list[dict]  # one per method, every ordered pair, and the published rows
    degraded: list[dict]  # the default method, one per level, on the query sessions' pairs


def query_sessions(places: list[GriefPlace], count: int, seed: int = SESSION_SEED) -> list[list[int]]:
    """The degraded rows' query sessions of each place: ``count`` of them, drawn once by ``seed``."""
    rng = np.random.default_rng(seed)
    return [
        sorted(int(s) for s in rng.choice(len(p.image_paths), min(count, len(p.image_paths)), replace=False))
        for p in places
    ]


def _degraded_errors(
    runtime: HeadingEstimator,
    place: GriefPlace,
    images: list[np.ndarray],
    taught: list[LocalFeatures],
    queries: list[int],
    levels: tuple[Degradation, ...],
    errors: dict[str, list[float]],
) -> None:
    """Each query session at each level against every other session, taught as it was recorded."""
    width = taught[0].image_size[0]
    fx = fx_like_simulator(width)
    for q in queries:
        for level in levels:
            key = f"{GRIEF}/{place.place}/{q}"
            live = (
                taught[q] if level.is_none else runtime.extractor.extract(degrade(images[q], level, fx, key))
            )
            for a in range(len(images)):
                if a == q:
                    continue
                pa, pq = runtime.matcher.match(taught[a], live).points(taught[a], live)
                est = runtime.shift_from_points(pa, pq, width)
                truth = float(place.shift_px[a, q])
                errors[level.name].append(abs(est.shift_px - truth) if est.valid else float("inf"))


def _error_figures(errors: list[float]) -> dict:
    e = np.array(errors)
    finite = e[np.isfinite(e)]
    return {
        "pairs": int(e.size),
        "error_rate": float(np.mean(e > TOLERANCE_PX)) if e.size else None,
        "median_abs_error_px": float(np.median(finite)) if finite.size else None,
        "tolerance_px": TOLERANCE_PX,
    }


def run(
    data: Path,
    xfeat_keypoints: int = 4096,
    lighterglue_keypoints: int = 1024,
    levels: tuple[Degradation, ...] = (),
    degrade_sessions: int = DEGRADE_SESSIONS,
) -> HeadingRun:
    """Every method on every ordered pair; then, for each of ``levels`` (none by default), the
    default method with degraded queries on ``degrade_sessions`` query sessions per place."""
    places = load_grief(dataset_dir(data, GRIEF))
    queries = query_sessions(places, degrade_sessions)
    default = HeadingConfig()
    runtime = runtime_heading()
    xfeat = create_extractor("xfeat", {"max_keypoints": xfeat_keypoints})
    xfeat_torch = create_extractor("xfeat", {"max_keypoints": xfeat_keypoints, "runtime": "torch"})
    orb = create_extractor("orb", {"max_keypoints": xfeat_keypoints})
    matchers = {
        "mnn": create_matcher("mnn", default.matcher.settings),
        "lighterglue": create_matcher("lighterglue"),
        "runtime": runtime.matcher,
        "pose": pose_matcher(RepeatSettings().pose),
    }
    estimators = {
        m.name: runtime
        if m.features == "runtime" and m.matcher == "runtime"
        else HeadingEstimator(dataclasses.replace(default, vote=m.vote), xfeat, matchers["mnn"])
        for m in METHODS
    }
    errors: dict[str, list[float]] = {m.name: [] for m in METHODS}
    degraded: dict[str, list[float]] = {level.name: [] for level in levels}
    match_keys = sorted({(m.features, m.matcher) for m in METHODS})
    total = sum(len(p.image_paths) * (len(p.image_paths) - 1) // 2 for p in places)
    with progress_bar(total=total, desc="GRIEF pairs", unit="pair", leave=False) as bar:
        for place, place_queries in zip(places, queries, strict=True):
            feats = []
            images = [read_rgb(path) for path in place.image_paths]
            for image in images:
                x = xfeat.extract(image)
                feats.append(
                    {
                        "xfeat": x,
                        "runtime": runtime.extractor.extract(image),
                        "xfeat_torch": xfeat_torch.extract(image),
                        "xfeat_lg": _top(x, lighterglue_keypoints),
                        "orb": orb.extract(image),
                    }
                )
            n = len(place.image_paths)
            for i in range(n):
                for j in range(i + 1, n):
                    points = {}
                    for key, matcher in match_keys:
                        fa, fb = feats[i][key], feats[j][key]
                        points[(key, matcher)] = matchers[matcher].match(fa, fb).points(fa, fb)
                    width = feats[i]["xfeat"].image_size[0]
                    for m in METHODS:
                        pa, pb = points[(m.features, m.matcher)]
                        for a, b, pts_a, pts_b in ((i, j, pa, pb), (j, i, pb, pa)):
                            est = estimators[m.name].shift_from_points(pts_a, pts_b, width)
                            truth = float(place.shift_px[a, b])
                            errors[m.name].append(abs(est.shift_px - truth) if est.valid else float("inf"))
                    bar.update(1)
            if levels:
                taught = [f["runtime"] for f in feats]
                _degraded_errors(runtime, place, images, taught, place_queries, levels, degraded)
    rows = [
        {
            "dataset": GRIEF,
            "method": m.name,
            "default": m.default,
            **_error_figures(errors[m.name]),
            "published": False,
        }
        for m in METHODS
    ]
    for name, rate in PUBLISHED:
        rows.append(
            {
                "dataset": GRIEF,
                "method": f"{name} (published, RAS 2017)",
                "default": False,
                "pairs": total * 2,
                "error_rate": rate,
                "median_abs_error_px": None,
                "tolerance_px": TOLERANCE_PX,
                "published": True,
            }
        )
    sessions = min(degrade_sessions, max(len(p.image_paths) for p in places))
    degraded_rows = [
        {
            "dataset": GRIEF,
            "level": level.name,
            "default": level.is_none,
            **_error_figures(degraded[level.name]),
            "query_sessions_per_place": sessions,
        }
        for level in levels
    ]
    return HeadingRun(rows, degraded_rows)


COLUMNS = [
    ("method", "method"),
    ("default", "default"),
    ("pairs", "pairs"),
    ("error_rate_pct", "error rate (%)"),
    ("median_abs_error_px", "median |error| (px)"),
]


DEGRADED_COLUMNS = [
    ("level", "query images"),
    ("default", "default"),
    ("pairs", "pairs"),
    ("error_rate_pct", "error rate (%)"),
    ("median_abs_error_px", "median |error| (px)"),
]


def _percent(rows: list[dict]) -> list[dict]:
    return [
        dict(r, error_rate_pct=None if r["error_rate"] is None else 100.0 * r["error_rate"]) for r in rows
    ]


def _main(args: argparse.Namespace) -> int:
    levels = tuple(parse_degradations(args.degrade))
    data = data_root(args.data)
    json_out = claim(args.json, "--json", force=args.force, folders=[data])
    start = time.perf_counter()
    result = run(data, args.xfeat_keypoints, args.lighterglue_keypoints, levels, args.degrade_sessions)
    elapsed = time.perf_counter() - start
    table = _percent(result.rows)
    print(
        f"GRIEF stromovka heading, every ordered session pair, error = |shift error| > {TOLERANCE_PX:.0f} px"
    )
    print(markdown_table(table, COLUMNS))
    runtime = RepeatSettings()
    print(
        "\nfull resolution 1024x384; the default row is the robot's heading measurement "
        f"({runtime.pose.extractor}, {runtime.measurement.heading.matcher}, "
        f"{runtime.measurement.heading.vote}); "
        f"XFeat {args.xfeat_keypoints} keypoints "
        f"(LighterGlue on the best {args.lighterglue_keypoints}, one match per unordered pair); "
        f"published rows are quoted, not measured; {elapsed:.0f} s"
    )
    sessions = result.degraded[0]["query_sessions_per_place"]
    print(
        f"\nThe default row with degraded query images (eval.degradations, the simulator's levels; the "
        f"taught image untouched): {sessions} query sessions per place (seed {SESSION_SEED}), each against "
        "every other session"
    )
    print(markdown_table(_percent(result.degraded), DEGRADED_COLUMNS))
    write_json(json_out, {"rows": result.rows, "degraded_rows": result.degraded, "seconds": elapsed})
    return 0


def register(evsub) -> None:
    parser = add_parser(evsub, "heading", "heading (image shift) error rate on GRIEF stromovka, all methods")
    parser.add_argument("--data", default=FROM_ENV, help="folder holding grief_stromovka/")
    parser.add_argument("--json", default=None, help="write the rows as JSON here")
    add_force_flag(parser)
    parser.add_argument("--xfeat-keypoints", type=int, default=4096, help="XFeat/ORB keypoints per image")
    parser.add_argument(
        "--lighterglue-keypoints", type=int, default=1024, help="keypoints given to LighterGlue"
    )
    parser.add_argument(
        "--degrade",
        default=DEFAULT_LEVELS,
        metavar="LIST",
        help="query-image degradations, one row each (comma-separated; knobs of a level joined by +): "
        "noise=S, exposure=G, motionblur=PX, dusk, night, harsh; none is the undegraded row",
    )
    parser.add_argument(
        "--degrade-sessions",
        default=DEGRADE_SESSIONS,
        **number_option(
            int, "query sessions per place in the degraded rows, drawn once by a fixed seed", ge=1
        ),
    )
    parser.set_defaults(func=_main)
