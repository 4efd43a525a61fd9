"""Every stop, whatever its cause, keeps the speed profile's limits; only the e-stop and an
obstacle at arm's length brake harder, and their commands say so."""

from __future__ import annotations

import numpy as np
import pytest

from guidenav.control.speed_profile import SpeedProfileConfig, profiled_step
from guidenav.eval.stop_runs import CAUSES, EMERGENCY_CAUSES, peaks_by_reason, reason_family, run_stop

DECEL_LIMIT, JERK_LIMIT = 0.5, 1.0  # m/s^2, m/s^3: what the README promises the traveller
PROFILE = SpeedProfileConfig()


@pytest.mark.parametrize("cause", [c for c in CAUSES if c not in EMERGENCY_CAUSES])
def test_each_stop_cause_keeps_within_the_deceleration_and_jerk_limits(cause):
    run = run_stop(cause)
    assert run.from_mps > 0.7  # it was at walking pace when the cause struck
    assert run.peak_decel_mps2 <= DECEL_LIMIT + 0.01, run
    assert run.peak_jerk_mps3 <= JERK_LIMIT, run
    assert run.reasons[-1] == "stop"  # and it came to rest


@pytest.mark.parametrize("cause, reason", [("estop", "estop"), ("path_blocked, close", "obstacle")])
def test_only_the_emergency_stops_brake_harder_and_their_commands_name_them(cause, reason):
    run = run_stop(cause)
    assert run.peak_decel_mps2 > DECEL_LIMIT and reason in run.reasons


@pytest.mark.parametrize("dt", [0.02, 0.1, 0.3])
@pytest.mark.parametrize("v0", [0.8, 0.3, 0.02])
def test_a_profiled_stop_lands_on_standing_still_within_the_jerk_limit(dt, v0):
    rng = np.random.default_rng(int(v0 * 100))
    v, a, t, speeds, times = v0, 0.0, 0.0, [v0], [0.0]
    while v > 0.0 and t < 10.0:
        step = dt * (1.0 + rng.uniform(0.0, 0.05))  # ticks of uneven length
        v, a = profiled_step(v, a, 0.0, step, PROFILE.decel_max, 0.5, PROFILE.jerk)
        t += step
        speeds.append(v)
        times.append(t)
    speeds.append(0.0)  # it then stands
    times.append(t + dt)
    accel = np.diff(speeds) / np.diff(times)
    jerk = np.diff(accel) / np.diff(times)[1:]
    assert v == 0.0 and min(speeds) == 0.0
    assert -accel.min() <= PROFILE.decel_max + 1e-9 and np.abs(jerk).max() <= JERK_LIMIT


def test_peaks_are_split_by_the_reason_of_each_command():
    t = np.arange(6) * 0.1
    v = np.array([0.8, 0.8, 0.75, 0.7, 0.3, 0.3])
    peaks = peaks_by_reason(
        t, v, ["pursuit", "pursuit", "paused", "paused", "obstacle", "pursuit+stop_ahead"]
    )
    assert peaks["paused"]["peak_decel_mps2"] == pytest.approx(0.5)
    assert peaks["paused"]["peak_jerk_mps3"] == pytest.approx(5.0)  # from 0 to -0.5 m/s^2 in one tick
    assert peaks["obstacle"]["peak_decel_mps2"] == pytest.approx(4.0)
    assert peaks["pursuit"]["ticks"] == 2 and reason_family("pursuit+stop_ahead; slow loop") == "pursuit"
