"""The ``null`` robot: nothing moves, every command is logged.

Used by the benchmark, by tests and to dry-run a route on a recorded sequence. With
``log_path`` set, each command is one JSON line flushed at once, so a process that is killed
leaves behind exactly the commands it sent (the safety tests read that file).
"""

from __future__ import annotations

import collections
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

from guidenav.config import setting
from guidenav.errors import GuideNavError
from guidenav.runtime.robots.base import ROBOTS
from guidenav.types import Command

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class NullRobotConfig:
    log_path: str = ""  # JSONL file of every command; empty: debug logging only
    keep_last: int = setting(1000, ge=1)  # commands kept in memory for inspection (a bounded deque)


@ROBOTS.register(NullRobotConfig, "logs commands, moves nothing (dry runs, benchmarks, tests)")
class NullRobot:
    command_timeout_s = None
    timeout_note = "nothing moves; no robot-side timeout is needed"

    def __init__(self, config: NullRobotConfig | None = None) -> None:
        self.config = config or NullRobotConfig()
        self.recent: collections.deque[tuple[str, Command]] = collections.deque(
            maxlen=max(1, self.config.keep_last)
        )
        self._file = None
        if self.config.log_path:
            path = Path(self.config.log_path)
            try:
                self._file = path.open("a", encoding="utf-8")
            except OSError as exc:
                raise GuideNavError(
                    f"cannot write the null robot's command log {path}: {exc.strerror}"
                ) from exc

    def _record(self, kind: str, cmd: Command) -> None:
        self.recent.append((kind, cmd))
        if self._file is not None:
            self._file.write(
                json.dumps({"t": time.time(), "kind": kind, "v": cmd.v, "w": cmd.w, "reason": cmd.reason})
                + "\n"
            )
            self._file.flush()
        else:
            log.debug("%s v=%.3f w=%.3f %s", kind, cmd.v, cmd.w, cmd.reason)

    def send(self, cmd: Command) -> None:
        self._record("send", cmd)

    def stop(self) -> None:
        self._record("stop", Command.stop("stop"))

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
