"""docs/SAFETY.md's table of stop causes is the one the code makes, and says what the code does."""

from __future__ import annotations

from pathlib import Path

import pytest

from guidenav.control.safety import PROFILED_STOPS, SafetyConfig
from guidenav.control.speed_profile import SpeedProfileConfig
from guidenav.control.stop_causes import markdown_table, stop_causes

DOC = Path(__file__).resolve().parents[2] / "docs" / "SAFETY.md"


def test_the_safety_doc_carries_the_generated_table():
    assert markdown_table() in DOC.read_text(encoding="utf-8"), (
        "docs/SAFETY.md's stop-cause table differs from guidenav.control.stop_causes.markdown_table(); "
        "paste its output there"
    )


# the stops that are said (not the quiet start before the first frame)
SAID_STOPS = [e for e in PROFILED_STOPS if e != "no_frame_yet"]


@pytest.mark.parametrize("event", SAID_STOPS)
def test_each_stop_of_the_safety_layer_has_its_row_with_its_deceleration(event):
    rows = {r.cause: r for r in stop_causes()}
    row = rows[f"`{event}`"]
    profile = SpeedProfileConfig()
    assert row.deceleration == f"the speed profile ({profile.decel_max:g} m/s², {profile.jerk:g} m/s³)"


def test_only_the_estop_and_the_close_obstacle_brake_harder_than_the_profile():
    rows = {r.cause: r.deceleration for r in stop_causes()}
    hard = {cause for cause, decel in rows.items() if "the speed profile" not in decel}
    assert hard == {"`estop`", "`path_blocked`, close", "SIGKILL, power loss"}


def test_the_table_follows_the_settings():
    table = markdown_table(SafetyConfig(stop_decel_v=5.0, stale_after_s=0.4), SpeedProfileConfig(jerk=0.6))
    assert "emergency (5 m/s²" in table and "no fresh frame for 0.4 s" in table
    assert "the speed profile (0.5 m/s², 0.6 m/s³)" in table
