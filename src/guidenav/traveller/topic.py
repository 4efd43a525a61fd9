"""Traveller commands from, and announcements and state to, ROS 2 topics over DDS.

A phone app, a button box on the harness or ``ros2 topic pub`` sends ``std_msgs/msg/String``
on ``/guidenav/traveller_command`` with ``start``, ``pause``, ``resume``, ``stop`` (also
``estop``, ``reset``, and ``heartbeat`` over and over from a handle or an app that is the
deadman, ``repeat --heartbeat``); ``DdsTravellerCommands`` hands them to ``TravellerControl``
through the same non-blocking ``poll()`` as the keyboard, which the safety watchdog's thread
polls too, so an e-stop here never waits for the main loop. Text that is not a command is logged and
dropped: a remote typo must not end a route halfway across a street.

``DdsEventPublisher`` publishes each event of a tick's row on ``/guidenav/events`` as a JSON
``std_msgs/String`` (``{"tick": 12, "stamp": 1718000000.1, "event": "lost", "text": "I am lost.
Stopping."}``: the tick and stamp are the telemetry's ``tick`` and ``wall_time_s``), so a speech
or haptic node elsewhere can voice it; the repeat loop hands the same events to the local
announcer (text, speech). Both use rmw's default QoS (reliable, volatile, keep-last 10), so a
command is not lost to a dropped packet and matches ``ros2 topic pub``/``echo`` defaults.

``DdsTrainerMarks`` is the trainer's side during teach: a landmark's name (``curb``,
``crossing``, ``door``, ``destination``, ``turn``) on ``/guidenav/trainer_command`` marks it
where the robot stands (``teach.marks``).

``DdsStatePublisher`` publishes the localizer's state every tick on ``/guidenav/state``, a JSON
``std_msgs/String`` (``{"tick": 12, "stamp": ..., "state": "tracking", "node": 4, ...}``: a few
telemetry columns, named as in docs/TELEMETRY.md). It is latched (transient local, keep-last
1), so ``ros2 topic echo`` started mid-route prints the current state at once.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from guidenav.errors import GuideNavError
from guidenav.mapping.map_schema import LANDMARKS
from guidenav.transport.msgs import String
from guidenav.transport.participant import Participant, default_qos, latched_qos
from guidenav.transport.rosout import INFO, RosoutPublisher
from guidenav.traveller.announcer import message_for
from guidenav.traveller.commands import TravellerCommand, parse_command

log = logging.getLogger(__name__)
T = TypeVar("T")


@dataclass(frozen=True)
class TravellerTopicConfig:
    domain_id: int | None = None  # None: $ROS_DOMAIN_ID, else 0
    command_topic: str = "guidenav/traveller_command"
    event_topic: str = "guidenav/events"
    state_topic: str = "guidenav/state"
    trainer_topic: str = "guidenav/trainer_command"


class _WordsOnTopic(Generic[T]):
    """The words received on one ``std_msgs/String`` topic since the last poll, in order, each
    read by ``read`` (a ``GuideNavError``: logged and dropped: a remote typo must change nothing)."""

    def __init__(self, config: TravellerTopicConfig, topic: str, read: Callable[[str], T]) -> None:
        self.config, self._read = config, read
        self._participant: Participant | None = Participant(config.domain_id)
        self._subscription = self._participant.subscription(topic, String, default_qos())

    def poll(self) -> list[T]:
        if self._participant is None:
            return []
        words = []
        for sample in self._subscription.take():
            try:
                words.append(self._read(sample.data))
            except GuideNavError as exc:
                log.warning("ignored on %s: %s", self._subscription.topic_name, exc)
        return words

    def close(self) -> None:
        if self._subscription is not None:
            self._subscription.close()
        self._subscription = None
        self._participant = None


class DdsTravellerCommands(_WordsOnTopic[TravellerCommand]):
    """A ``CommandSource``: commands received on ``command_topic`` since the last poll, in order."""

    def __init__(self, config: TravellerTopicConfig | None = None) -> None:
        config = config or TravellerTopicConfig()
        super().__init__(config, config.command_topic, parse_command)


def parse_landmark(text: str) -> str:
    word = text.strip().lower()
    if word not in LANDMARKS:
        raise GuideNavError(f"{word!r} is no landmark; known: {', '.join(LANDMARKS)}")
    return word


class DdsTrainerMarks(_WordsOnTopic[str]):
    """A ``MarkSource`` (``teach.marks``): landmark names received on ``trainer_topic``."""

    def __init__(self, config: TravellerTopicConfig | None = None) -> None:
        config = config or TravellerTopicConfig()
        super().__init__(config, config.trainer_topic, parse_landmark)


def event_message(tick: int, stamp: float, event: str) -> String:
    """One event as it goes on ``event_topic``."""
    payload = {"tick": tick, "stamp": stamp, "event": event, "text": message_for(event)}
    return String(json.dumps(payload))


class DdsEventPublisher:
    """A ``RowSink`` (``repeat.loop``): publishes each event of a tick's row on ``event_topic``,
    and, given ``rosout``, logs it there too at INFO (``tick 12: [lost] I am lost. Stopping.``)."""

    def __init__(
        self, config: TravellerTopicConfig | None = None, rosout: RosoutPublisher | None = None
    ) -> None:
        self.config = config or TravellerTopicConfig()
        self.rosout = rosout
        self._participant: Participant | None = Participant(self.config.domain_id)
        self._publication = self._participant.publication(self.config.event_topic, String, default_qos())

    @property
    def subscribers(self) -> int:
        """How many remote readers currently receive the events."""
        return self._publication.subscribers if self._participant is not None else 0

    def write(self, record: dict) -> None:
        """``record``: one telemetry row (``step_record``); its ``events`` joined by ";"."""
        if self._participant is None:
            return
        tick, stamp = record["tick"], record["wall_time_s"]
        for event in filter(None, record["events"].split(";")):
            self._publication.write(event_message(tick, stamp, event))
            if self.rosout is not None:
                self.rosout.log(INFO, f"tick {tick}: [{event}] {message_for(event)}", stamp)

    def close(self) -> None:
        """Give subscribers a moment to acknowledge the last event ("finished"), then leave."""
        if self._participant is None:
            return
        if self._publication.subscribers:
            self._publication.wait_for_acks(0.5)
        self._publication.close()
        self._publication = None
        self._participant = None


# The telemetry columns (docs/TELEMETRY.md) that a listener of the state topic needs.
STATE_FIELDS = (
    "tick",
    "monotonic_s",
    "state",
    "node",
    "confidence",
    "goal_reached",
    "paused",
    "route_along_m",
    "route_lateral_m",
    "cmd_v_mps",
    "cmd_w_radps",
    "cmd_reason",
)


class DdsStatePublisher:
    """Publishes each tick's state on ``state_topic`` (latched: a late subscriber gets the last)."""

    def __init__(self, config: TravellerTopicConfig | None = None) -> None:
        self.config = config or TravellerTopicConfig()
        self._participant: Participant | None = Participant(self.config.domain_id)
        self._publication = self._participant.publication(self.config.state_topic, String, latched_qos())

    def write(self, record: dict) -> None:
        """``record``: one telemetry row (``step_record``)."""
        if self._participant is None:
            return
        payload = {"stamp": record["wall_time_s"], **{name: record[name] for name in STATE_FIELDS}}
        self._publication.write(String(json.dumps(payload)))

    def close(self) -> None:
        if self._participant is None:
            return
        self._publication.close()
        self._publication = None
        self._participant = None
