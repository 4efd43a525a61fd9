"""The repeat run's event stream: which events are news, so that every sink gets the same ones.

The live loop (``repeat.loop``) hands each tick's events, its own and the pipeline's, through
``ProblemAnnouncements.admit``; what it admits goes to every sink alike (the telemetry, rerun,
the DDS events and ``/rosout``, the announcer).
"""

from __future__ import annotations

from collections.abc import Callable

from guidenav.traveller.announcer import Announcer

# Events that are problems: said once, and while they keep coming back at most every reminder_s.
PROBLEMS = ("stale", "stale_odometry", "no_depth", "lost", "invalid_pose", "slow_loop", "no_heartbeat")


class ProblemAnnouncements:
    """Admits each event, but a problem (``PROBLEMS``) at most once every ``reminder_s``: a loop
    that trips the same stop every tick must not say it every tick. What it admits is the run's
    event stream, which every sink gets alike (the telemetry, rerun, DDS, the announcer); the
    stop itself shows on every tick it holds, in the telemetry's ``cmd_reason``."""

    def __init__(self, announcer: Announcer, reminder_s: float, clock: Callable[[], float]) -> None:
        self.announcer, self.reminder_s, self.clock = announcer, reminder_s, clock
        self._said_at: dict[str, float] = {}
        self.count: dict[str, int] = {}

    def admit(self, event: str) -> bool:
        """Whether ``event`` is news now (counted when it is)."""
        if event in PROBLEMS:
            now, said = self.clock(), self._said_at.get(event)
            if said is not None and now - said < self.reminder_s:
                return False
            self._said_at[event] = now
        self.count[event] = self.count.get(event, 0) + 1
        return True

    def announce(self, event: str) -> None:
        if self.admit(event):
            self.announcer.announce(event)
