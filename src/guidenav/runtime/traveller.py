"""The traveller's commands: start, pause, resume, go, stop (and e-stop / reset).

Commands come from any number of sources with a ``poll() -> list[TravellerCommand]``
method that never blocks: the terminal keyboard here, a DDS topic in
``guidenav.runtime.traveller_topic``. ``TravellerControl`` merges them into one state the loop reads
each tick. Textual commands (a DDS string, a config) go through ``parse_command``.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from typing import IO, Protocol

from guidenav.errors import GuideNavError
from guidenav.terminal import KeyPresses


class TravellerCommand(str, enum.Enum):
    START = "start"
    PAUSE = "pause"
    RESUME = "resume"
    GO = "go"  # move on from a curb or an on-command turn where the robot waits (runtime.stops)
    STOP = "stop"  # end the route: controlled stop, then the loop exits
    ESTOP = "estop"  # latched emergency stop
    RESET = "reset"  # clears the e-stop (the robot stays paused until resumed)


def parse_command(text: str) -> TravellerCommand:
    try:
        return TravellerCommand(text.strip().lower())
    except ValueError as exc:
        known = ", ".join(c.value for c in TravellerCommand)
        raise GuideNavError(f"unknown traveller command {text!r}; known: {known}") from exc


class CommandSource(Protocol):
    def poll(self) -> list[TravellerCommand]:
        """Commands received since the last poll; returns at once."""
        ...

    def close(self) -> None: ...


KEYS = {
    "s": TravellerCommand.START,
    "p": TravellerCommand.PAUSE,
    "r": TravellerCommand.RESUME,
    "g": TravellerCommand.GO,
    "q": TravellerCommand.STOP,
    "x": TravellerCommand.ESTOP,
    "c": TravellerCommand.RESET,
}
KEY_HELP = "keys: s start, p pause, r resume, g go (at a curb or turn), q stop, x e-stop, c clear e-stop"


class KeyboardCommands(KeyPresses[TravellerCommand]):
    """The traveller's single key presses (``KEYS``, either case), read without blocking."""

    def __init__(self, stream: IO[str] | None = None) -> None:
        super().__init__(KEYS, stream, ignore_case=True)


class TravellerControl:
    """Merged traveller state: started, paused, stop requested, e-stop events.

    ``poll`` returns the events to announce (``started``, ``paused``, ``resumed``) and the
    commands the safety layer must act on (e-stop, reset) as the loop needs them.
    """

    def __init__(self, sources: Sequence[CommandSource], wait_for_start: bool = False) -> None:
        self.sources = list(sources)
        self.started = not wait_for_start
        self.paused = False
        self.stop_requested = False

    @property
    def holding(self) -> bool:
        """True while the robot must stand: not started yet, or paused."""
        return not self.started or self.paused

    def poll(self) -> list[TravellerCommand]:
        """Apply every pending command; returns those that changed something, in order."""
        changed = []
        for source in self.sources:
            for cmd in source.poll():
                if self._apply(cmd):
                    changed.append(cmd)
        return changed

    def _apply(self, cmd: TravellerCommand) -> bool:
        if cmd == TravellerCommand.START:
            if self.started and not self.paused:
                return False
            self.started, self.paused = True, False
            return True
        if cmd == TravellerCommand.PAUSE:
            if self.paused and self.started:
                return False
            self.paused = True
            return True
        if cmd == TravellerCommand.RESUME:
            if not self.paused:
                return False
            self.paused, self.started = False, True
            return True
        if cmd == TravellerCommand.STOP:
            self.stop_requested = True
            return True
        if cmd == TravellerCommand.RESET:
            self.paused = True  # after an e-stop the traveller resumes explicitly
        return True

    def close(self) -> None:
        for source in self.sources:
            source.close()
