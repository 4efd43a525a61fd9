"""The Robot contract and the registry every robot interface registers in.

A robot only ever receives commands from ``guidenav.control.safety.SafeDriver``. Each robot
states the robot-side command timeout we rely on when our process dies without sending a
stop (``command_timeout_s`` and ``timeout_note``); docs/SAFETY.md collects them.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from guidenav.registry import Registry
from guidenav.types import Command


@runtime_checkable
class Robot(Protocol):
    """A body that takes (v, w) commands.

    ``command_timeout_s``: after how long without a new command the robot stops by itself
    (None: it does not, or nothing moves). ``timeout_note``: where that behaviour comes from.
    """

    name: str
    command_timeout_s: float | None
    timeout_note: str

    def send(self, cmd: Command) -> None:
        """Command a body velocity; called once per control tick."""
        ...

    def stop(self) -> None:
        """Command zero velocity now."""
        ...

    def close(self) -> None:
        """Release the link to the robot (after a stop)."""
        ...


ROBOTS: Registry[Robot] = Registry("robot", package="guidenav.runtime.robots")
