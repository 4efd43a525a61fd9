"""What each stop cause does: the table of docs/SAFETY.md, made from the safety layer's own
constants and settings, so the doc cannot drift from the code.

``tests/control/test_stop_causes.py`` checks that docs/SAFETY.md carries ``markdown_table()``
verbatim; ``experiments/exit_table.py`` measures the exits' last command and deceleration profile
beside it (docs/results/safety_exit_table.json).
"""

from __future__ import annotations

from dataclasses import dataclass

from guidenav.control.safety import PROFILED_STOPS, SafetyConfig
from guidenav.control.speed_profile import SpeedProfileConfig


@dataclass(frozen=True)
class StopCause:
    """One row: the cause (the safety event or the way the process ends), what triggers it, how
    the robot is brought to rest, whether the stop holds by itself, and what lets it go on."""

    cause: str
    trigger: str
    deceleration: str
    latched: str
    resumes: str


def _deceleration(kind: str, c: SafetyConfig, profile: SpeedProfileConfig) -> str:
    if kind == "instant":
        return "none: zero at once"
    if kind == "emergency":
        return f"emergency ({c.stop_decel_v:g} m/s², {c.stop_decel_w:g} rad/s²)"
    if kind == "profiled":
        decel = min(profile.decel_max, c.decel_v)
        return f"the speed profile ({decel:g} m/s², {profile.jerk:g} m/s³)"
    return kind


def _kind(event: str) -> str:
    """The deceleration the safety layer applies to ``event`` (``SafetyLayer._decide``)."""
    if event == "estop":
        return "instant"
    if event in PROFILED_STOPS:
        return "profiled"
    raise ValueError(f"{event} is no stop of the safety layer")


def stop_causes(
    config: SafetyConfig | None = None, profile: SpeedProfileConfig | None = None
) -> tuple[StopCause, ...]:
    c, speed = config or SafetyConfig(), profile or SpeedProfileConfig()
    p = c.path

    def row(event: str, trigger: str, latched: str, resumes: str) -> StopCause:
        return StopCause(f"`{event}`", trigger, _deceleration(_kind(event), c, speed), latched, resumes)

    emergency, comfortable = _deceleration("emergency", c, speed), _deceleration("profiled", c, speed)
    return (
        row("estop", "`x` key, `estop` on the topic; the watchdog thread polls it too, so it never waits "
            "for a tick", "yes, until `reset` (`c`)", "`reset`, then `resume`"),
        row("nonfinite", "NaN/inf in the proposed command or the clock", "no", "the next finite tick"),
        row("stale", f"no fresh frame for {c.stale_after_s:g} s (`stale_after_s`), by the capture stamp "
            "where the source has one; damaged frames count as none", "no", "a fresh frame"),
        row("stale_odometry", "a source that supplies odometry (`go2:`, `ros2:` or `bag:` with an odometry "
            f"topic) gives frames without fresh odometry for {c.stale_after_s:g} s", "no", "fresh odometry"),
        row("no_depth", "`safety.path.mode=depth` and a frame without depth (a source that declares none "
            "is refused at start)", "no", "a frame with depth"),
        row("deadman", "`--heartbeat S` and no `heartbeat` for so long that the stop ends S after the last "
            "beat", "yes (paused)", "beats again, then `resume`"),
        row("lost", "the localizer is LOST", "no", "TRACKING again"),
        StopCause("`path_blocked`, close", f"an obstacle in the corridor within `hard_stop_m` "
                  f"({p.hard_stop_m:g} m) plus the emergency stopping distance", emergency,
                  f"until clear for {p.clear_for_s:g} s", "the corridor clear"),
        StopCause("`path_blocked`", f"an obstacle within the stop distance ({p.stop_distance_m:g} m at rest)",
                  f"the braking curve onto `standoff_m` ({p.standoff_m:g} m), at most {comfortable}",
                  f"until clear for {p.clear_for_s:g} s", "the corridor clear"),
        row("arrived", "the end of the route, earned (docs/RESULTS.md, the wrong route)",
            "yes, for the route", "a new route"),
        row("invalid_pose", f"{c.invalid_poses_to_stop} invalid pose estimates in a row, the speed scaled "
            "down before", "no", "one valid estimate"),
        row("paused", "`pause`, not started yet, waiting at a curb or turn for `go`", "yes",
            "`resume`, `start`, `go`"),
        StopCause("`slow_loop`", "ticks longer than the loop's period (smoothed)",
                  f"none: the speed cap scales with period / tick, to 0 at {c.stale_after_s:g} s, within "
                  f"{comfortable}", "no", "ticks back to their period"),
        StopCause("watchdog", f"`drive` not called for {c.stale_after_s:g} s (a stalled tick)",
                  f"{comfortable}, a command every {c.ramp_period_s:g} s from the watchdog thread, each over "
                  "the real time since the last", "no", "the loop's next tick"),
        StopCause("normal end", "arrived, end of source, `--max-seconds`, `stop`",
                  f"the loop's own ticks, holding: {comfortable}; then `close()`", "—", "—"),
        StopCause("Ctrl-C, SIGTERM, SIGHUP, an exception", "the loop's `finally`",
                  f"`close()`: {comfortable}, a command every {c.ramp_period_s:g} s over the real time, "
                  "bounded, then the final stop", "—", "—"),
        StopCause(
            "SIGKILL, power loss", "—", "nothing can be sent: the robot's own command timeout", "—", "—"
        ),
    )


def markdown_table(config: SafetyConfig | None = None, profile: SpeedProfileConfig | None = None) -> str:
    lines = ["| cause | trigger | deceleration | latched? | what resumes |", "|---|---|---|---|---|"]
    for r in stop_causes(config, profile):
        lines.append(f"| {r.cause} | {r.trigger} | {r.deceleration} | {r.latched} | {r.resumes} |")
    return "\n".join(lines)


__all__ = ["StopCause", "markdown_table", "stop_causes"]
