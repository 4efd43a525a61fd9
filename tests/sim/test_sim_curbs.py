"""The simulator's curb ground truth and what the closed loop judges from it: where the robot
stood at each curb, the curbs entered without a "go", and the peaks of the commanded speed."""

from __future__ import annotations

import numpy as np
import pytest

from guidenav.eval.closed_loop.loop import RepeatLog
from guidenav.eval.closed_loop.rules import Intervention
from guidenav.eval.closed_loop.walking import curb_stops, smoothness, walking_figures, walking_totals
from guidenav.sim.curbs import curb_edges, in_roadway
from guidenav.sim.paths import Polyline
from guidenav.sim.world import TownConfig

CONFIG = TownConfig()  # pitch 43 m, roadway within 4.5 m of each centre line


def test_a_path_across_a_street_steps_off_the_sidewalk_at_the_near_curb_only():
    pitch, o = CONFIG.pitch_m, CONFIG.walk_offset_m
    # along the right-hand sidewalk of an east-west street, across the north-south street at x = pitch
    path = Polyline(np.array([[pitch - 20.0, -o], [pitch + 20.0, -o]]))
    edges = curb_edges(CONFIG, path)
    assert edges == pytest.approx([20.0 - CONFIG.road_half_m], abs=0.03)
    assert in_roadway(CONFIG, np.array([[pitch, -o], [pitch - 10.0, -o]])).tolist() == [True, False]
    # a right turn round the block corner crosses nothing
    corner = Polyline(np.array([[pitch - 20.0, -o], [pitch - o, -o], [pitch - o, -o - 20.0]]))
    assert curb_edges(CONFIG, corner).size == 0


def _log(front_s: np.ndarray, v: np.ndarray, events: list[str], gos: list[tuple[float, float]]) -> RepeatLog:
    n = len(front_s)
    log = RepeatLog("r", "noon", np.zeros((2, 2)), corner_s=np.array([50.0]), keyframe_s=np.arange(0.0, 60.0))
    log.curb_s, log.front_m, log.gos = np.array([20.0, 40.0]), 0.3, gos
    log.ticks = {
        "t": np.arange(n) * 0.2,
        "s": front_s - 0.3,
        "v": v,
        "events": np.array(events),
        "reason": np.array(["pursuit"] * n),
    }
    return log


def test_stop_errors_and_a_curb_entered_without_go_are_measured_from_the_truth():
    front = np.concatenate([np.linspace(0.0, 19.9, 100), np.full(20, 19.9), np.linspace(19.9, 45.0, 100)])
    events = [""] * len(front)
    events[100] = "stop:curb:"
    events[110] = "stop:curb:"  # a reminder: the same stop
    events[119] = "go:curb:"
    log = _log(front, np.full(len(front), 0.5), events, gos=[(119 * 0.2, 19.6)])
    result = curb_stops(log)
    assert result["stops"] == 1 and result["stop_error_m"] == [pytest.approx(-0.1)]
    assert result["entered_without_go"] == 1  # the curb at 40 m: driven over without a stop or a go
    assert result["carried_past"] == 0
    totals = walking_totals([walking_figures(log)], 45.0)
    assert totals["stop_error_m"] == (pytest.approx(0.1), pytest.approx(0.1))
    assert totals["entered_without_go"] == 1 and totals["curbs"] == 2


def test_a_curb_the_observer_carried_the_robot_past_is_not_entered():
    front = np.concatenate([np.linspace(0.0, 18.0, 50), np.linspace(22.0, 30.0, 50)])
    result = curb_stops(_log(front, np.full(100, 0.5), [""] * 100, gos=[]))
    assert result["carried_past"] == 1 and result["entered_without_go"] == 0


def test_peaks_of_the_commanded_speed_leave_out_emergency_stops_and_interventions():
    v = np.array([0.8] * 10 + [0.7, 0.6, 0.5] + [0.5] * 10 + [0.0] + [0.0] * 10)
    log = _log(np.linspace(0.0, 10.0, len(v)), v, [""] * len(v), gos=[])
    log.ticks["reason"][23] = "estop"  # an emergency stop (the only other: an obstacle at arm's length)
    peaks = smoothness(log)
    assert peaks["peak_decel"] == pytest.approx(0.5)  # 0.1 m/s per 0.2 s tick
    assert peaks["peak_jerk"] == pytest.approx(2.5)  # from 0 to -0.5 m/s^2 in one tick
    assert peaks["peak_decel_all"] == pytest.approx(2.5)  # the e-stop's: 0.5 m/s in one tick
    log.interventions = [Intervention(10 * 0.2, 3.0, "xte", 0.0, 0.0)]
    assert smoothness(log)["peak_decel"] == 0.0  # the only slowing was the intervention's
