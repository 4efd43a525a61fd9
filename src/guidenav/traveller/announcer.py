"""What the traveller hears: events of the repeat loop turned into short sentences.

Backends are pluggable through ``ANNOUNCERS``: ``text`` (a log line on stderr, the default
where no speech synthesiser exists), ``speech`` (espeak-ng), ``none``; ``auto`` picks speech
when the espeak-ng binary is installed. Event kinds: started, turn_ahead:left|right, lost,
arrived, the safety stops (stale: no fresh frame; stale_odometry; no_depth; deadman: the
heartbeat stopped; estop; invalid_pose: a run of bad pose estimates; nonfinite), slow_loop,
waiting_for_start, no_deadman, paused, resumed, finished. Each has a short sentence in ``MESSAGES``;
``robot_hold:REASON`` / ``robot_ready`` (the robot's own state holds it, ``control.robot_gate``)
say their reason.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import IO, Protocol

from guidenav.config import setting
from guidenav.control.robot_gate import hold_text
from guidenav.errors import GuideNavError
from guidenav.registry import NoSettings, Registry
from guidenav.traveller.cues import cue_text
from guidenav.traveller.stops import stop_text

MESSAGES = {
    "started": "Starting the route.",
    "turn_ahead:left": "Turn left ahead.",
    "turn_ahead:right": "Turn right ahead.",
    "lost": "I am lost. Stopping.",
    "arrived": "You have arrived.",
    "stale": "Camera problem. Stopping.",
    "estop": "Emergency stop.",
    "invalid_pose": "I cannot see the way. Stopping.",
    "nonfinite": "Internal error. Stopping.",
    "paused": "Paused.",
    "resumed": "Resuming.",
    "finished": "Route ended.",
    "path_blocked": "Path blocked. Waiting.",
    "path_clear": "Path clear. Going on.",
    "stale_odometry": "Odometry problem. Stopping.",
    "no_depth": "No depth from the camera. Stopping.",
    "deadman": "Handle released. Stopping. Hold it and say resume.",
    "no_heartbeat": "Hold the handle first.",
    "slow_loop": "Running slowly. Slowing down.",
    "waiting_for_start": "Ready. Say start to go.",
    "no_deadman": "No deadman is active: only stop and the emergency stop stop me.",
}


def message_for(event: str) -> str:
    if event in MESSAGES:
        return MESSAGES[event]
    spoken = cue_text(event) or stop_text(event) or hold_text(event)
    return spoken or event.replace("_", " ").capitalize() + "."


class Announcer(Protocol):
    def announce(self, event: str) -> None: ...

    def close(self) -> None: ...


ANNOUNCERS: Registry[Announcer] = Registry("announcer")


@dataclass(frozen=True)
class TextConfig:
    prefix: str = "guidenav:"


@ANNOUNCERS.register(TextConfig, "one line per event on stderr", name="text")
class TextAnnouncer:
    """One line per event on stderr (or any stream): the default, and the log of what was said."""

    def __init__(self, config: TextConfig | None = None, stream: IO[str] | None = None) -> None:
        self.config = config or TextConfig()
        self._stream = stream
        self.said: list[str] = []

    def announce(self, event: str) -> None:
        text = message_for(event)
        self.said.append(event)
        stream = self._stream or sys.stderr
        stream.write(f"{self.config.prefix} [{event}] {text}\n")  # one write: no other output inside a line
        stream.flush()

    def close(self) -> None:
        """Nothing to release."""


@dataclass(frozen=True)
class SpeechConfig:
    binary: str = "espeak-ng"
    # a little slower than espeak's 175: outdoors, with traffic noise
    words_per_minute: int = setting(150, ge=80, le=450)
    voice: str = "en"


def espeak_command(binary: str, config: SpeechConfig, text: str, wav_path: str | None = None) -> list[str]:
    """The espeak-ng call that says ``text`` (to the speakers, or into ``wav_path`` instead), so
    that what a test records is what the traveller hears."""
    command = [binary, "-v", config.voice, "-s", str(config.words_per_minute)]
    return [*command, *(["-w", wav_path] if wav_path else []), text]


@ANNOUNCERS.register(SpeechConfig, "espeak-ng speech (plus the text line)", name="speech")
class SpeechAnnouncer:
    """Speaks through espeak-ng without blocking the control loop.

    A new announcement interrupts one still being spoken: the latest news ("lost") matters
    more than the end of an older sentence. Every event is also written as a text line.
    """

    def __init__(self, config: SpeechConfig | None = None) -> None:
        self.config = config or SpeechConfig()
        self._binary = shutil.which(self.config.binary)
        if self._binary is None:
            raise GuideNavError(
                f"speech announcer needs {self.config.binary!r} on PATH; use --announcer text"
            )
        self._text = TextAnnouncer()
        self._speaking: subprocess.Popen | None = None

    def announce(self, event: str) -> None:
        self._text.announce(event)
        if self._speaking is not None and self._speaking.poll() is None:
            self._speaking.terminate()
        self._speaking = subprocess.Popen(
            espeak_command(self._binary, self.config, message_for(event)),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )

    def close(self) -> None:
        """Let the last sentence ("arrived", "stopped") finish, within a few seconds."""
        if self._speaking is None:
            return
        deadline = time.monotonic() + 5.0
        while self._speaking.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        if self._speaking.poll() is None:
            self._speaking.kill()
            self._speaking.wait()


@ANNOUNCERS.register(NoSettings, "silent", name="none")
class SilentAnnouncer:
    def __init__(self, config: NoSettings | None = None) -> None:
        """No settings: the config is taken for the registry's sake."""

    def announce(self, event: str) -> None:
        """Says nothing (benchmarks)."""

    def close(self) -> None:
        """Nothing to release."""


def create_announcer(name: str = "auto") -> Announcer:
    """``auto``: speech when espeak-ng is installed, otherwise text."""
    if name == "auto":
        name = "speech" if shutil.which(SpeechConfig().binary) else "text"
    return ANNOUNCERS.create(name)
