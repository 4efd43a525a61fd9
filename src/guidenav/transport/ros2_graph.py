"""The ROS 2 graph entry that makes GuideNav a node: ``ros2 node list`` shows ``/guidenav``.

ROS 2 does not learn its nodes from DDS discovery. Every rmw_cyclonedds participant publishes
a ``rmw_dds_common/msg/ParticipantEntitiesInfo`` sample on the DDS topic ``ros_discovery_info``
(no ``rt/`` prefix; reliable, transient local, keep-last 1): the participant's gid and, per
node, its name, namespace and the gids of its readers and writers. ``ros2 node list`` lists
those nodes, and ``ros2 node info`` pairs the gids with the endpoints DDS discovery found. A gid
is the endpoint's 16-byte DDS GUID, zero-padded to the distribution's gid size. The participant
also carries ``enclave=/;`` in its user data, as every rmw participant does.

The gid size is the one wire difference between distributions: 24 bytes up to Humble, 16 from
Iron on (Jazzy). rmw_cyclonedds announces no type information, so a reader of the other size
would match and decode garbage; the size therefore follows ``$ROS_DISTRO``, which every ROS
setup script exports, and defaults to Humble's, which the Go2 runs.
"""

# No ``from __future__ import annotations``: the binding resolves field annotations at class
# creation, and the classes below are made inside a function (see msgs.py).
import os
import threading
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as types
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.topic import Topic

from guidenav.errors import GuideNavError
from guidenav.transport.qos import latched_qos

DISCOVERY_TOPIC = "ros_discovery_info"
NODE_NAME = "guidenav"
NODE_NAMESPACE = "/"
ENCLAVE_USER_DATA = b"enclave=/;"
# rmw_dds_common's Gid: char[24] data up to Humble (Foxy, Galactic), uint8[16] from Iron on.
_GID_BYTES = {"foxy": 24, "galactic": 24, "humble": 24}
_LATER_GID_BYTES = 16
DEFAULT_DISTRO = "humble"


def gid_bytes(distro: str | None = None) -> int:
    """The gid size of ``distro`` (default: ``$ROS_DISTRO``, else Humble)."""
    name = (distro if distro is not None else os.environ.get("ROS_DISTRO", "")).strip().lower()
    name = name or DEFAULT_DISTRO
    if not name.isalpha():
        raise GuideNavError(f"ROS_DISTRO must be a distribution name such as humble or jazzy, got {name!r}")
    return _GID_BYTES.get(name, _LATER_GID_BYTES)


@dataclass(frozen=True)
class DiscoveryTypes:
    """rmw_dds_common's three message types, for one gid size."""

    gid: type
    node: type
    participant: type


@cache
def discovery_types(size: int) -> DiscoveryTypes:
    """The types of ``ros_discovery_info`` with ``size``-byte gids, defined once per size.

    Built here rather than at import because the array length is part of the type; ``char`` in
    a ``.msg`` file is ``uint8`` in IDL, and the names are bounded at 256 as in the ``.msg``.
    """

    @dataclass
    @annotate.final
    class Gid(IdlStruct, typename="rmw_dds_common::msg::dds_::Gid_"):
        data: types.array[types.uint8, size] = field(default_factory=lambda: bytes(size))

    @dataclass
    @annotate.final
    class NodeEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::NodeEntitiesInfo_"):
        node_namespace: types.bounded_str[256] = ""
        node_name: types.bounded_str[256] = ""
        reader_gid_seq: types.sequence[Gid] = field(default_factory=list)
        writer_gid_seq: types.sequence[Gid] = field(default_factory=list)

    @dataclass
    @annotate.final
    class ParticipantEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"):
        gid: Gid = field(default_factory=Gid)
        node_entities_info_seq: types.sequence[NodeEntitiesInfo] = field(default_factory=list)

    return DiscoveryTypes(Gid, NodeEntitiesInfo, ParticipantEntitiesInfo)


def gid_of(entity: Any, size: int) -> bytes:
    """An entity's DDS GUID as a ROS gid: its 16 bytes, then zeros up to ``size``."""
    guid = entity.guid.bytes
    return guid + bytes(size - len(guid))


def participant_qos() -> Qos:
    return Qos(Policy.Userdata(ENCLAVE_USER_DATA), Policy.EntityName(NODE_NAME))


class Ros2NodeEntry:
    """The node ``/guidenav`` on one participant: republished whenever an endpoint comes or goes."""

    def __init__(self, participant: DomainParticipant, distro: str | None = None) -> None:
        self._size = gid_bytes(distro)
        self._types = discovery_types(self._size)
        self._participant_gid = gid_of(participant, self._size)
        topic = Topic(participant, DISCOVERY_TOPIC, self._types.participant)
        # what rmw_dds_common gives ros_discovery_info: reliable, transient local, keep-last 1
        self._writer = DataWriter(participant, topic, latched_qos())
        self._readers: dict[str, bytes] = {}
        self._writers: dict[str, bytes] = {}
        self._lock = threading.Lock()
        self._publish()

    def add_reader(self, reader: Any) -> None:
        self._add(self._readers, reader)

    def add_writer(self, writer: Any) -> None:
        self._add(self._writers, writer)

    def remove(self, entity: Any) -> None:
        with self._lock:
            key = str(entity.guid)
            self._readers.pop(key, None)
            self._writers.pop(key, None)
            self._publish()

    def _add(self, table: dict[str, bytes], entity: Any) -> None:
        with self._lock:
            table[str(entity.guid)] = gid_of(entity, self._size)
            self._publish()

    def _publish(self) -> None:
        t = self._types
        node = t.node(
            node_namespace=NODE_NAMESPACE,
            node_name=NODE_NAME,
            reader_gid_seq=[t.gid(g) for g in self._readers.values()],
            writer_gid_seq=[t.gid(g) for g in self._writers.values()],
        )
        self._writer.write(t.participant(gid=t.gid(self._participant_gid), node_entities_info_seq=[node]))
