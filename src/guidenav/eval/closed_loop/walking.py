"""What a traveller walking with the robot would judge: the stops at curbs, and the smoothness.

- **Stops** (``curb_stops``): at each stop the robot announces at a curb (``stop:curb``), the
  distance along the route from its front, where it stands when the traveller says go, to the
  curb edge it stopped for (positive: past the
  edge). A curb is *entered without a go* when the robot's front passes its edge by more than
  ``EDGE_PASSED_M`` (the stop accuracy asked for: a step into the street) by driving, with no
  "go" from the traveller since the robot came near it; a curb the observer carried the robot
  past (a reset after an intervention) is neither.
- **Smoothness** (``smoothness``): peak deceleration and jerk of the commanded speed, from one
  control tick to the next. Over every tick, and over the ticks outside e-stops and emergency
  stops (an intervention's e-stop and placement, a person stepping in at arm's length): those
  stops are meant to be abrupt; every other stop keeps the speed profile's limits.
"""

from __future__ import annotations

import numpy as np

from guidenav.control.safety import EMERGENCY_STOPS
from guidenav.eval.closed_loop.loop import RepeatLog
from guidenav.traveller.cues import parse_cue

RESET_JUMP_M = 0.5  # a position step longer than this in one tick is a reset, not driving
EDGE_PASSED_M = 0.3  # the front this far past an edge is in the street (a stop error beyond the target)
NEAR_CURB_M = 3.0  # a stop or a go this close before an edge is for that edge
# command reasons of stops meant to be abrupt: the e-stop and an obstacle at arm's length (every
# other stop goes through the speed profile, control.safety)
EMERGENCY_REASONS = EMERGENCY_STOPS
AFTER_INTERVENTION_S = 1.5  # the e-stop, the placement and the restart after an intervention


def _events(log: RepeatLog) -> list[tuple[int, str]]:
    return [
        (k, event)
        for k, text in enumerate(log.ticks.get("events", []))
        for event in str(text).split("; ")
        if event
    ]


def curb_stops(log: RepeatLog) -> dict:
    """Stop errors at curbs (m, signed, per stop) and the curbs entered without a go."""
    s, t = log.ticks["s"], log.ticks["t"]
    front = s + log.front_m
    errors, answered = [], True
    events = _events(log)
    for n, (k, event) in enumerate(events):
        if event.startswith("go:"):
            answered = True
        if not event.startswith("stop:curb") or not answered:
            continue  # a reminder of a stop already counted
        answered = False
        # where it stood: at the traveller's go (it may still roll a little after saying "stop")
        k = next((k2 for k2, e2 in events[n + 1 :] if e2.startswith("go:")), len(front) - 1)
        gap = log.curb_s - front[k]
        near = np.flatnonzero(np.abs(gap) <= NEAR_CURB_M)
        if near.size:
            edge = log.curb_s[near[np.argmin(np.abs(gap[near]))]]
            errors.append(float(front[k] - edge))
    entered, carried = 0, 0
    for edge in log.curb_s:
        over = np.flatnonzero(front > edge + EDGE_PASSED_M)
        if over.size == 0:
            continue  # the run ended before this curb
        k = int(over[0])
        if k == 0 or abs(s[k] - s[k - 1]) > RESET_JUMP_M:
            carried += 1
            continue
        approached = np.flatnonzero((front[:k] >= edge - NEAR_CURB_M) & (front[:k] <= edge + EDGE_PASSED_M))
        since = t[approached[0]] if approached.size else t[k]
        if not any(since <= go_t <= t[k] for go_t, _ in log.gos):
            entered += 1
    return {
        "curbs": int(len(log.curb_s)),
        "stops": len(errors),
        "stop_error_m": [round(e, 3) for e in errors],
        "entered_without_go": entered,
        "carried_past": carried,
    }


def smoothness(log: RepeatLog) -> dict:
    """Peak deceleration (m/s^2) and |jerk| (m/s^3) of the commanded speed, all ticks and outside
    e-stops and emergency stops."""
    t, v = np.asarray(log.ticks["t"], float), np.asarray(log.ticks["v"], float)
    if len(t) < 3:
        return {"peak_decel": 0.0, "peak_jerk": 0.0, "peak_decel_all": 0.0, "peak_jerk_all": 0.0}
    dt = np.diff(t)
    accel = np.diff(v) / dt
    jerk = np.diff(accel) / dt[1:]
    reasons = np.asarray(log.ticks.get("reason", [""] * len(t)), str)
    calm = np.array([not any(r.startswith(e) for e in EMERGENCY_REASONS) for r in reasons])
    for i in log.interventions:
        calm &= ~((t >= i.t_s - 0.01) & (t <= i.t_s + AFTER_INTERVENTION_S))
    # a difference is calm when every tick it spans is
    calm_accel = calm[1:] & calm[:-1]
    calm_jerk = calm_accel[1:] & calm_accel[:-1]

    def peak(values: np.ndarray, mask: np.ndarray | None = None, sign: float = 1.0) -> float:
        chosen = values if mask is None else values[mask]
        return round(float(np.max(sign * chosen)) if chosen.size else 0.0, 3)

    return {
        "peak_decel": max(0.0, peak(accel, calm_accel, -1.0)),
        "peak_jerk": peak(np.abs(jerk), calm_jerk),
        "peak_decel_all": max(0.0, peak(accel, None, -1.0)),
        "peak_jerk_all": peak(np.abs(jerk)),
    }


def cue_timing(log: RepeatLog) -> list[dict]:
    """Each spoken cue and stop, with how far before its event it came: a turn cue before the
    nearest corner ahead, a curb cue or stop before the nearest curb edge ahead (m, of the front)."""
    s = log.ticks["s"]
    out = []
    for k, event in _events(log):
        cue = parse_cue(event)
        if cue is not None:
            kind = cue[0]
        elif event.startswith("stop:"):
            kind = "stop:" + event.split(":")[1]
        else:
            continue
        base = "turn" if kind.endswith("turn") else "curb"
        targets, here = (log.corner_s, s[k]) if base == "turn" else (log.curb_s, s[k] + log.front_m)
        ahead = targets[targets >= here - 0.5] - here if len(targets) else np.zeros(0)
        if ahead.size:
            before = round(float(ahead.min()), 2)
            out.append({"cue": kind, "said_m": cue[2] if cue else 0, "before_m": before})
    return out


def path_stops(log: RepeatLog) -> dict:
    """The path-blocked stops, those with nothing in the walking corridor (false stops), and the
    emergency stops among them (someone stepped in closer than a comfortable stop needs)."""
    reasons = [str(r) for r in log.ticks.get("reason", [])]
    emergencies = sum(1 for a, b in zip(["", *reasons], reasons, strict=False) if b == "obstacle" != a)
    return {
        "stops": len(log.path_stops),
        "false": sum(1 for *_, truly in log.path_stops if not truly),
        "emergency": emergencies,
    }


def walking_figures(log: RepeatLog) -> dict:
    """One route's curb stops, smoothness, cue timing and path-blocked stops, as ``RouteResult.walking``."""
    if "events" not in log.ticks or "reason" not in log.ticks:
        return {}
    return {
        "curbs": curb_stops(log),
        "smoothness": smoothness(log),
        "cues": cue_timing(log),
        "path": path_stops(log),
    }


def _p(values: list[float], q: float) -> float:
    return round(float(np.percentile(values, q)), 3) if values else 0.0


def walking_totals(routes: list[dict], distance_m: float) -> dict:
    """Pooled over routes: |stop error| p50 / p95, curbs entered without a go, the peaks, and per
    cue type how far before its event it came (p50, min, max)."""
    routes = [r for r in routes if r]
    errors = [abs(e) for r in routes for e in r["curbs"]["stop_error_m"]]
    by_cue: dict[str, list[float]] = {}
    for r in routes:
        for cue in r["cues"]:
            kind = f"{cue['cue']} in {cue['said_m']} m" if cue["said_m"] else cue["cue"]  # per distance said
            by_cue.setdefault(kind, []).append(cue["before_m"])
    peaks = [r["smoothness"] for r in routes]
    return {
        "curbs": sum(r["curbs"]["curbs"] for r in routes),
        "curb_stops": len(errors),
        "stop_error_m": (_p(errors, 50), _p(errors, 95)),
        "stop_error_max_m": round(max(errors), 3) if errors else 0.0,
        "entered_without_go": sum(r["curbs"]["entered_without_go"] for r in routes),
        "carried_past": sum(r["curbs"]["carried_past"] for r in routes),
        "peak_decel": max((p["peak_decel"] for p in peaks), default=0.0),
        "peak_jerk": max((p["peak_jerk"] for p in peaks), default=0.0),
        "peak_decel_all": max((p["peak_decel_all"] for p in peaks), default=0.0),
        "peak_jerk_all": max((p["peak_jerk_all"] for p in peaks), default=0.0),
        "cues": {
            kind: {"n": len(v), "before_m_p50": _p(v, 50), "min": min(v), "max": max(v)}
            for kind, v in sorted(by_cue.items())
        },
        "path_stops": sum(r["path"]["stops"] for r in routes),
        "path_emergency_stops": sum(r["path"].get("emergency", 0) for r in routes),
        "false_path_stops": sum(r["path"]["false"] for r in routes),
        "false_path_stops_per_km": round(sum(r["path"]["false"] for r in routes) / (distance_m / 1000.0), 2)
        if distance_m > 0
        else 0.0,
        "distance_m": round(distance_m, 1),
    }


def walking_table(total: dict) -> str:
    """The curb stops, the peaks and the cue timing, as tables to paste."""
    lines = [
        "| curbs | stops | stop error p50 / p95 / max (m) | entered without go | carried past | "
        "peak decel / jerk (outside e-stops) | peak decel / jerk (all ticks) |",
        "|---|---|---|---|---|---|---|",
        f"| {total['curbs']} | {total['curb_stops']} | {total['stop_error_m'][0]:.2f} / "
        f"{total['stop_error_m'][1]:.2f} / {total['stop_error_max_m']:.2f} | {total['entered_without_go']} | "
        f"{total['carried_past']} | {total['peak_decel']:.2f} m/s² / {total['peak_jerk']:.2f} m/s³ | "
        f"{total['peak_decel_all']:.2f} / {total['peak_jerk_all']:.2f} |",
        "",
        "| path-blocked stops | of them emergency stops | with the corridor clear (false) | false per km |",
        "|---|---|---|---|",
        f"| {total['path_stops']} | {total['path_emergency_stops']} | {total['false_path_stops']} | "
        f"{total['false_path_stops_per_km']:.2f} |",
        "",
        "| cue | said | metres before its event, p50 (min-max) |",
        "|---|---|---|",
    ]
    for kind, c in total["cues"].items():
        lines.append(f"| {kind} | {c['n']} | {c['before_m_p50']:.1f} ({c['min']:.1f}-{c['max']:.1f}) |")
    return "\n".join(lines)


__all__ = [
    "cue_timing",
    "curb_stops",
    "path_stops",
    "smoothness",
    "walking_figures",
    "walking_table",
    "walking_totals",
]
