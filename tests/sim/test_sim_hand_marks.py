"""A trainer who marks by hand: each curb key press comes a reaction time late, drawn per mark;
the teach places the mark where the robot was its ``mark_reaction_s`` before the press, and the
closed loop still judges the stops against the true curb."""

from pathlib import Path

import numpy as np
import pytest

from guidenav.eval.closed_loop.scenario import ScenarioConfig, curb_marks, mark_reaction
from guidenav.sim.conditions import parse_conditions
from guidenav.sim.curbs import curb_edges
from guidenav.sim.trainer import TeachRun, TrainerConfig, hand_marked
from guidenav.sim.world import Route, Town, TownConfig


def _straight_run(speed: np.ndarray, dt: float = 0.1) -> TeachRun:
    x = np.concatenate([[0.0], np.cumsum(speed[:-1] * dt)])
    poses = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    route = Route("r", np.array([[0.0, 0.0], [x[-1], 0.0]]), ())
    return TeachRun(Path("unused"), 1000.0 + np.arange(len(x)) * dt, poses, route)


def test_each_mark_comes_a_reaction_time_late_at_the_speed_the_robot_had():
    run = _straight_run(np.full(400, 1.0))  # 1 m/s for 40 s
    spots = np.array([5.0, 12.0, 20.0, 31.0])
    pressed, delays = hand_marked(run, spots, TrainerConfig().mark_reaction_s, np.random.default_rng(0))
    assert np.all((delays >= 0.3) & (delays <= 0.7)) and np.ptp(delays) > 0.05  # drawn per mark
    marks = np.interp(pressed, run.times_s, run.arc_m)
    assert marks - spots == pytest.approx(delays, abs=0.11)  # 1 m/s: as many metres late as seconds
    standing_run = _straight_run(np.concatenate([np.full(100, 1.0), np.zeros(50), np.full(100, 1.0)]))
    pressed, _ = hand_marked(standing_run, np.array([9.9]), (0.3, 0.7), np.random.default_rng(1))
    marks = np.interp(pressed, standing_run.times_s, standing_run.arc_m)
    assert marks == pytest.approx([9.9], abs=0.11)  # the robot stood while the key was pressed


def test_handmarks_makes_the_curb_marks_late_and_the_curbs_stay_true():
    cfg = TownConfig()
    pitch, o = cfg.pitch_m, cfg.walk_offset_m
    # a straight walk at 1 m/s along a sidewalk, across the north-south street at x = pitch: one curb
    base = _straight_run(np.full(400, 1.0))
    run = TeachRun(base.bag, base.times_s, base.poses + [pitch - 20.0, -o, 0.0], base.route)
    town = Town.of(cfg, ())
    edge = 20.0 - cfg.road_half_m
    (truth,), (no_delay,) = curb_marks(town, run, 0.3, None, seed=5)
    assert truth == pytest.approx(edge - 0.3, abs=0.05) and no_delay == 0.0
    hand = ScenarioConfig(teach_conditions=parse_conditions("noon,handmarks"))
    reaction = mark_reaction(hand)
    assert reaction == TrainerConfig().mark_reaction_s and mark_reaction(ScenarioConfig()) is None
    assert mark_reaction(ScenarioConfig(repeat_conditions=parse_conditions("handmarks"))) == reaction
    (late,), (delay,) = curb_marks(town, run, 0.3, reaction, seed=5)
    assert 0.3 <= delay <= 0.7 and late - truth == pytest.approx(delay, abs=0.11)
    # the teach's back-dating (its mark_reaction_s) takes the mark back by that long at 1 m/s
    (backdated,), _ = curb_marks(town, run, 0.3, reaction, seed=5, backdate_s=0.5)
    assert backdated == pytest.approx(late - 0.5, abs=0.02)
    assert abs(backdated - truth) <= 0.2 + 0.11  # within the reaction draw's half width of the curb
    assert curb_edges(cfg, run.path) == pytest.approx([edge], abs=0.03)  # what the stops are judged against
    assert parse_conditions("handmarks").label == "noon,handmarks"
