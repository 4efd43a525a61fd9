"""Interventions and turn success are counted the way a person beside the robot would count them."""

import dataclasses

import numpy as np

from guidenav.sim.closed_loop import ClosedLoopConfig, Intervention, Observer, RepeatLog
from guidenav.sim.metrics import ablation_table, per_km_text, summarise, totals
from guidenav.types import LocalizerState

T, L = LocalizerState.TRACKING, LocalizerState.LOST
CFG = ClosedLoopConfig(xte_limit_m=0.75, lost_limit_s=5.0, stuck_limit_s=20.0)


def test_cross_track_error_beyond_the_limit_is_an_intervention():
    obs = Observer(CFG)
    assert obs.judge(0.0, 0.0, 0.74, T, False) is None
    assert obs.judge(0.1, 0.1, -0.76, T, False) == "xte"


def test_collision_comes_first():
    assert Observer(CFG).judge(0.0, 0.0, 0.9, T, True) == "collision"


def test_lost_counts_only_after_five_seconds_and_recovery_resets_the_clock():
    obs = Observer(CFG)
    for k in range(50):  # 4.9 s lost
        assert obs.judge(k * 0.1, k * 0.1, 0.0, L, False) is None
    assert obs.judge(5.0, 5.0, 0.0, T, False) is None  # recovered
    for k in range(50):
        assert obs.judge(5.1 + k * 0.1, 5.1, 0.0, L, False) is None
    assert obs.judge(10.2, 5.1, 0.0, L, False) == "lost"


def test_standing_still_too_long_is_an_intervention_and_reset_clears_it():
    obs = Observer(CFG)
    assert obs.judge(0.0, 1.0, 0.0, T, False) is None
    assert obs.judge(19.9, 1.2, 0.0, T, False) is None
    assert obs.judge(20.1, 1.3, 0.0, T, False) == "stuck"
    obs.reset(20.1, 2.3)
    assert obs.judge(25.0, 2.3, 0.0, T, False) is None


def _log(interventions: list[Intervention], reached_m: float, completed: bool) -> RepeatLog:
    n = 1000
    s = np.linspace(0.0, reached_m, n)
    log = RepeatLog("r", "evening", np.zeros((2, 2)), corner_s=np.array([20.0, 50.0, 80.0]),
                    keyframe_s=np.arange(0.0, 100.0, 1.0))
    log.ticks = {"t": np.arange(n) * 0.1, "x": s, "y": np.zeros(n), "s": s, "xte": np.full(n, 0.1),
                 "node": np.round(s).astype(int), "gt_node": np.round(s).astype(int) + 1,
                 "state": np.array(["TRACKING"] * n), "ms": np.full(n, 20.0)}
    log.interventions = interventions
    log.completed = completed
    return log


def test_turn_fails_only_when_an_intervention_is_near_it():
    near_second = Intervention(10.0, 53.0, "xte", 0.0, 0.0)
    far_from_all = Intervention(11.0, 35.0, "lost", 0.0, 0.0)
    r = summarise(_log([near_second, far_from_all], 100.0, True), config=CFG)
    assert (r.turns_ok, r.turns, r.interventions) == (2, 3, 2)
    assert r.intervention_kinds == {"xte": 1, "lost": 1}
    assert r.loc_err_mean_kf == 1.0


def test_turns_not_reached_are_not_successes():
    r = summarise(_log([], 60.0, False), config=CFG)
    assert r.turns_ok == 2


def test_totals_per_km():
    r = summarise(_log([Intervention(1.0, 5.0, "xte", 0, 0)], 100.0, True), config=CFG)
    t = totals([r, r])
    assert t["interventions_per_km"] == round(2 / (t["distance_m"] / 1000), 3)
    assert t["turn_success_rate"] == 1.0


def test_a_variant_that_never_drove_has_no_rate_not_zero():
    stood = dataclasses.replace(summarise(_log([Intervention(1.0, 0.0, "stuck", 0, 0)], 100.0, False),
                                          config=CFG), distance_m=0.0)
    t = totals([stood])
    assert t["interventions_per_km"] is None and per_km_text(t) == "n/a (0 m driven)"
    assert "n/a (0 m driven)" in ablation_table({"filter=single": [stood]})
