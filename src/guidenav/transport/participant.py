"""One DDS participant per process and domain, a ROS 2 node, with ROS 2's topic names and QoS.

A ROS 2 topic ``/cmd_vel`` is the DDS topic ``rt/cmd_vel``. Endpoints only match when their
QoS is compatible, so we use what ``rmw`` uses: the *default* profile (reliable, volatile,
keep-last 10) for commands and events, the *sensor data* profile (best effort, volatile,
keep-last 5) for camera streams, and a latched one (transient local, keep-last 1) for state;
every writer has autodispose off, as rmw sets it. A best-effort reader matches both reliable and best-effort
writers, which is why frame readers use it: camera drivers publish either way.

The network side (interface, peers) is Cyclone's own configuration, ``CYCLONEDDS_URI``, exactly
as for a ROS 2 node; ``ROS_DOMAIN_ID`` has its usual meaning through the configs' ``domain_id``.
"""

from __future__ import annotations

import ctypes
import os
import re
import threading
import time
import uuid
import weakref
from typing import Any

from cyclonedds.core import (
    DDSException,
    InstanceState,
    ReadCondition,
    SampleState,
    ViewState,
    WaitSet,
)
from cyclonedds.domain import DomainParticipant
from cyclonedds.internal import InvalidSample, dds_c_t, load_cyclonedds
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from guidenav.errors import GuideNavError
from guidenav.transport.qos import default_qos, latched_qos, sensor_data_qos  # noqa: F401 (re-exported)
from guidenav.transport.ros2_graph import Ros2NodeEntry, participant_qos

ROS2_TOPIC_PREFIX = "rt/"
# RTPS maps the domain id into UDP ports; 232 is the largest that fits with default port settings.
MAX_DOMAIN_ID = 232
_ROS2_NAME_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
# Domains this process has joined through Participant: Cyclone creates a domain's network
# configuration with its first participant, after which the Unitree SDK cannot create it again.
_joined_domains: set[int] = set()


def joined_domains() -> frozenset[int]:
    return frozenset(_joined_domains)


def ros2_topic_name(name: str) -> str:
    """A ROS 2 topic name (``/cmd_vel``, ``cmd_vel``, ``/ns/image_raw``) as its DDS topic name.

    Relative names resolve against the root namespace, as for a node started without a
    namespace. Names that ROS 2 would reject are rejected here too, in one line, so a typo
    never turns into a silently unmatched topic.
    """
    tokens = name.strip().lstrip("/").split("/")
    if not name.strip() or not all(_ROS2_NAME_TOKEN.fullmatch(token) for token in tokens):
        raise GuideNavError(
            f"{name!r} is not a valid ROS 2 topic name (letters, digits and '_' between '/', "
            "no token starting with a digit)"
        )
    return ROS2_TOPIC_PREFIX + "/".join(tokens)


def resolve_domain_id(domain_id: int | None) -> int:
    """An explicit id, else ``$ROS_DOMAIN_ID``, else 0, as every ROS 2 tool does."""
    if domain_id is not None:
        return domain_id
    raw = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not raw:
        return 0
    if not raw.isdigit():
        raise GuideNavError(f"ROS_DOMAIN_ID must be a non-negative integer, got {raw!r}")
    return int(raw)


# Matched-endpoint counts are read from the entity's status on demand, not kept by a Listener.
# A Listener's callbacks are ctypes thunks owned by a Python object in a reference cycle; once
# the cyclic GC frees it, the binding (0.10.2) can skip deleting the C entity (its registry is
# a WeakValueDictionary, cleared before finalizers run), and the next match event (a peer
# leaving) calls freed memory: a segfault with no Python frame, long after the endpoint's test.
_ddsc = load_cyclonedds()
_ddsc.dds_get_publication_matched_status.argtypes = [
    ctypes.c_int32, ctypes.POINTER(dds_c_t.publication_matched_status)
]
_ddsc.dds_get_subscription_matched_status.argtypes = [
    ctypes.c_int32, ctypes.POINTER(dds_c_t.subscription_matched_status)
]


def _matched_count(entity: DataWriter | DataReader) -> int:
    """How many remote endpoints ``entity`` (a writer or a reader) matches now; 0 if unknown."""
    if isinstance(entity, DataWriter):
        getter, status = _ddsc.dds_get_publication_matched_status, dds_c_t.publication_matched_status()
    else:
        getter, status = _ddsc.dds_get_subscription_matched_status, dds_c_t.subscription_matched_status()
    return int(status.current_count) if getter(entity._ref, ctypes.byref(status)) == 0 else 0


def wait_until(predicate, timeout_s: float, poll_s: float = 0.01) -> bool:
    """Poll ``predicate`` until it is true or ``timeout_s`` has passed; never blocks longer."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll_s)
    return True


class _Domain:
    """This process's one DDS participant on a domain: its ROS 2 node entry and its topics.

    A ROS 2 process is one participant per domain (rmw creates one per context) with its nodes
    on it, so the robot, the frame source and the traveller topics of one repeat share this:
    ``ros2 node list`` then shows one ``/guidenav`` owning all their topics.
    """

    def __init__(self, domain_id: int) -> None:
        try:
            self.participant = DomainParticipant(domain_id, qos=participant_qos())
        except DDSException as exc:
            raise GuideNavError(
                f"cannot join DDS domain {domain_id}: {exc.msg} "
                "(check CYCLONEDDS_URI and the network interface)"
            ) from exc
        self.node = Ros2NodeEntry(self.participant)
        self.topics: dict[str, tuple[Topic, type]] = {}
        self.lock = threading.Lock()


# Kept while any Participant handle (and so any endpoint) uses it; then it leaves the domain.
_domains: weakref.WeakValueDictionary[int, _Domain] = weakref.WeakValueDictionary()
_domains_lock = threading.Lock()


class Participant:
    """A handle on the process's participant for one domain, handing out ROS 2-named endpoints."""

    def __init__(self, domain_id: int | None) -> None:
        domain_id = resolve_domain_id(domain_id)
        if not 0 <= domain_id <= MAX_DOMAIN_ID:
            raise GuideNavError(f"DDS domain id must be within 0..{MAX_DOMAIN_ID}, got {domain_id}")
        with _domains_lock:
            domain = _domains.get(domain_id)
            if domain is None:
                domain = _Domain(domain_id)
                _domains[domain_id] = domain
        _joined_domains.add(domain_id)
        self.domain_id = domain_id
        self._domain = domain

    @property
    def guid(self) -> uuid.UUID:
        """The DDS participant's GUID: the gid its ROS 2 node entry is published under."""
        return self._domain.participant.guid

    def _topic(self, ros2_name: str, message_type: type) -> Topic:
        """One Topic per name; DDS ties a topic name to a single type within a participant."""
        dds_name = ros2_topic_name(ros2_name)
        with self._domain.lock:
            topics = self._domain.topics
            if dds_name not in topics:
                topics[dds_name] = (Topic(self._domain.participant, dds_name, message_type), message_type)
            topic, known_type = topics[dds_name]
        if known_type is not message_type:
            raise GuideNavError(
                f"topic {ros2_name} is already used with {known_type.__name__}, not {message_type.__name__}"
            )
        return topic

    def publication(self, ros2_name: str, message_type: type, qos: Qos | None = None) -> Publication:
        return Publication(self._domain, self._topic(ros2_name, message_type), qos or default_qos())

    def subscription(self, ros2_name: str, message_type: type, qos: Qos | None = None) -> Subscription:
        return Subscription(self._domain, self._topic(ros2_name, message_type), qos or default_qos())


class Publication:
    """A DataWriter that knows how many subscribers it has and can wait for them to acknowledge."""

    def __init__(self, domain: _Domain, topic: Topic, qos: Qos) -> None:
        self._domain = domain  # the participant outlives its endpoints
        self._writer = DataWriter(domain.participant, topic, qos)
        self.topic_name = topic.name
        domain.node.add_writer(self._writer)

    def close(self) -> None:
        """Leave the node's entry; the writer itself goes with the last reference to it."""
        self._domain.node.remove(self._writer)

    @property
    def subscribers(self) -> int:
        return _matched_count(self._writer)

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        return wait_until(lambda: self.subscribers > 0, timeout_s)

    def write(self, sample: Any) -> None:
        self._writer.write(sample)

    def wait_for_acks(self, timeout_s: float) -> bool:
        """True once every matched reliable subscriber has acknowledged all samples written.

        Calls the C function behind ``DataWriter.wait_for_acks`` directly: in binding 0.10.2 that
        method raises AttributeError on a timeout (it tests ``Exception.DDS_RETCODE_TIMEOUT``).
        """
        ret = self._writer._wait_for_acks(self._writer._ref, duration(seconds=timeout_s))
        if ret == 0:
            return True
        if ret == DDSException.DDS_RETCODE_TIMEOUT:
            return False
        raise DDSException(ret, f"while waiting for acknowledgements on {self.topic_name}")


class Subscription:
    """A DataReader with bounded waits: every blocking call here takes a timeout."""

    def __init__(self, domain: _Domain, topic: Topic, qos: Qos) -> None:
        self._domain = domain
        self._reader = DataReader(domain.participant, topic, qos)
        self._waitset = WaitSet(domain.participant)
        self._waitset.attach(ReadCondition(self._reader, SampleState.Any | ViewState.Any | InstanceState.Any))
        self._lock = threading.Lock()
        self.topic_name = topic.name
        domain.node.add_reader(self._reader)

    def close(self) -> None:
        """Leave the node's entry; the reader itself goes with the last reference to it."""
        self._domain.node.remove(self._reader)

    @property
    def publishers(self) -> int:
        return _matched_count(self._reader)

    def take(self, max_samples: int = 64) -> list[Any]:
        """Every sample received since the last call (up to the history depth), oldest first."""
        with self._lock:
            samples = self._reader.take(max_samples)
        return [s for s in samples if not isinstance(s, InvalidSample)]

    def take_latest(self, timeout_s: float) -> Any | None:
        """The newest sample, waiting up to ``timeout_s`` for one; older queued samples are dropped."""
        deadline = time.monotonic() + timeout_s
        while True:
            samples = self.take()
            if samples:
                return samples[-1]
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._waitset.wait(duration(seconds=remaining))
