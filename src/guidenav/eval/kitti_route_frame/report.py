"""The figures of a run: per-mode summaries of the records, pooled over the sequences, and
the rows and columns of the printed tables."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from guidenav.eval.kitti_route_frame.protocol import as_pose
from guidenav.geometry import relative_odometry, wrap_angle
from guidenav.localization.fine.route_frame import EstimatorStatus

POSITION_KINDS = ("pnp", "two_view")


def percentile(values: list[float], q: float) -> float | None:
    """The ``q``-th percentile of the finite values; None when there are none."""
    finite = [v for v in values if math.isfinite(v)]
    return float(np.percentile(finite, q)) if finite else None


def step_errors(poses: np.ndarray, truth: np.ndarray) -> dict[str, float | None]:
    """Consecutive keyframe steps of ``poses`` against the true steps: translation (m) and yaw (deg)."""
    trans, yaw = [], []
    for k in range(len(poses) - 1):
        a, b = (
            relative_odometry(as_pose(poses[k]), as_pose(poses[k + 1])),
            relative_odometry(as_pose(truth[k]), as_pose(truth[k + 1])),
        )
        trans.append(math.hypot(a.x - b.x, a.y - b.y))
        yaw.append(abs(math.degrees(wrap_angle(a.yaw - b.yaw))))
    return {
        "step_error_m_p50": percentile(trans, 50),
        "step_error_m_p95": percentile(trans, 95),
        "step_yaw_error_deg_p50": percentile(yaw, 50),
        "step_yaw_error_deg_p95": percentile(yaw, 95),
    }


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """p50/p95 of |along|, |lateral|, |heading| and the shares of frames by measurement."""
    n = len(records)
    along = [abs(r["along_error_m"]) for r in records]
    lateral = [abs(r["lateral_error_m"]) for r in records]
    heading = [abs(r["heading_error_deg"]) for r in records]
    tracking = [r for r in records if r["status"] == EstimatorStatus.TRACKING.value]
    kinds = {}
    for r in records:
        key = f"{r['kind']}{'' if r['accepted'] else ' (not accepted)'}"
        kinds[key] = kinds.get(key, 0) + 1
    return {
        "frames": n,
        "accepted_share": sum(r["accepted"] for r in records) / n if n else None,
        "position_fix_share": sum(r["accepted"] and r["kind"] in POSITION_KINDS for r in records) / n
        if n
        else None,
        "pnp_fix_share": sum(r["accepted"] and r["kind"] == "pnp" for r in records) / n if n else None,
        "lost": sum(r["status"] == EstimatorStatus.LOST.value for r in records),
        "starts": sum(r["start"] for r in records),
        "along_m_p50": percentile(along, 50),
        "along_m_p95": percentile(along, 95),
        "lateral_m_p50": percentile(lateral, 50),
        "lateral_m_p95": percentile(lateral, 95),
        "heading_deg_p50": percentile(heading, 50),
        "heading_deg_p95": percentile(heading, 95),
        "kinds": kinds,
        # the same on the frames the estimator called TRACKING (a position fix within lost_after_m)
        "tracking_frames": len(tracking),
        "tracking_along_m_p95": percentile([abs(r["along_error_m"]) for r in tracking], 95),
        "tracking_lateral_m_p95": percentile([abs(r["lateral_error_m"]) for r in tracking], 95),
        "tracking_heading_deg_p95": percentile([abs(r["heading_error_deg"]) for r in tracking], 95),
    }


def pooled(sequences: list[dict[str, Any]], modes: tuple[str, ...]) -> dict[str, dict[str, Any]]:
    return {m: summarise([r for s in sequences for r in s["modes"][m]["records"]]) for m in modes}


# the localization errors every table of this evaluation ends with
ERROR_COLUMNS = [
    ("along_m_p50", "|along| p50 (m)"),
    ("along_m_p95", "|along| p95 (m)"),
    ("lateral_m_p50", "|lateral| p50 (m)"),
    ("lateral_m_p95", "|lateral| p95 (m)"),
    ("heading_deg_p50", "|heading| p50 (°)"),
    ("heading_deg_p95", "|heading| p95 (°)"),
]
RESULT_COLUMNS = [
    ("sequence", "sequence"),
    ("mode", "mode"),
    ("frames", "frames"),
    ("position_fix_share", "position fix"),
    ("accepted_share", "any accepted"),
    ("lost", "LOST"),
    ("starts", "starts"),
    *ERROR_COLUMNS,
]
STRUCTURE_COLUMNS = [
    ("sequence", "sequence"),
    ("keyframes", "keyframes"),
    ("true_route_m", "route (m)"),
    ("scale_source", "scale"),
    ("path_source", "path poses"),
    ("keyframes_with_points", "keyframes with points"),
    ("median_points", "median points"),
    ("pairs", "pairs kept"),
    ("path_step_p50", "path step err p50 (m)"),
    ("path_step_p95", "p95 (m)"),
    ("path_yaw_p50", "path step yaw err p50 (°)"),
    ("odom_step_p95", "odometry step err p95 (m)"),
    ("odom_yaw_p50", "odometry step yaw err p50 (°)"),
]


def structure_table_row(s: dict[str, Any]) -> dict[str, Any]:
    """A sequence's structure row with its nested step errors flattened for ``STRUCTURE_COLUMNS``."""
    row = dict(s)
    row.update(
        path_step_p50=s["path"]["step_error_m_p50"],
        path_step_p95=s["path"]["step_error_m_p95"],
        path_yaw_p50=s["path"]["step_yaw_error_deg_p50"],
        odom_step_p95=s["teach_odometry"]["step_error_m_p95"],
        odom_yaw_p50=s["teach_odometry"]["step_yaw_error_deg_p50"],
    )
    return row


def result_rows(sequences: list[dict[str, Any]], modes: tuple[str, ...]) -> list[dict[str, Any]]:
    rows = [
        {"sequence": s["sequence"], "mode": m, **s["modes"][m]["summary"]} for s in sequences for m in modes
    ]
    rows += [{"sequence": "pooled", "mode": m, **summary} for m, summary in pooled(sequences, modes).items()]
    return rows


DEGRADED_COLUMNS = [
    ("level", "query images"),
    ("frames", "frames"),
    ("pnp_fix_share", "PnP fix"),
    ("position_fix_share", "position fix"),
    ("lost", "LOST"),
    ("starts", "starts"),
    *ERROR_COLUMNS,
]


def degraded_rows(sequences: list[dict[str, Any]], levels: list[str]) -> list[dict[str, Any]]:
    """The ``pnp`` mode per degradation level, pooled over the sequences; ``none`` is the mode's
    own run on the undegraded images (the pooled ``pnp`` row of the main table)."""
    rows = []
    for level in levels:
        runs = [s["modes"]["pnp"] if level == "none" else s["degraded"][level] for s in sequences]
        rows.append(
            {"level": level, "default": level == "none", **summarise([r for m in runs for r in m["records"]])}
        )
    return rows
