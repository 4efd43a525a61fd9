"""GuideNav as a ROS 2 node: what ``ros2 node list`` / ``node info`` / ``topic echo`` would see.

The peer process reads the ROS 2 graph the way the ROS 2 tools do, from outside: the
``ros_discovery_info`` samples (with its own copy of rmw_dds_common's types, Humble's 24-byte
gids), paired with DDS's own discovery of participants and endpoints. All on loopback, on a
domain of this test's own, with every wait bounded.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("cyclonedds")

from guidenav.errors import GuideNavError  # noqa: E402
from guidenav.robots import create_robot  # noqa: E402
from guidenav.transport.participant import Participant  # noqa: E402
from guidenav.transport.ros2_graph import discovery_types, gid_bytes  # noqa: E402
from guidenav.traveller.topic import (  # noqa: E402
    STATE_FIELDS,
    DdsEventPublisher,
    DdsStatePublisher,
    DdsTravellerCommands,
    TravellerTopicConfig,
)

# Prints what `ros2 node list` and `ros2 node info` derive from the participant whose gid is
# `argv[3]`, once its node has `argv[2]` writers;
# then, after a line on stdin, once it has one writer fewer (the robot closed).
GRAPH_READER = """
import json, sys, time
from dataclasses import dataclass
import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as t
from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsParticipant, BuiltinTopicDcpsPublication
from cyclonedds.builtin import BuiltinTopicDcpsSubscription
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

@dataclass
@annotate.final
class Gid(IdlStruct, typename="rmw_dds_common::msg::dds_::Gid_"):
    data: t.array[t.uint8, 24]

@dataclass
@annotate.final
class NodeEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::NodeEntitiesInfo_"):
    node_namespace: t.bounded_str[256]
    node_name: t.bounded_str[256]
    reader_gid_seq: t.sequence[Gid]
    writer_gid_seq: t.sequence[Gid]

@dataclass
@annotate.final
class ParticipantEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"):
    gid: Gid
    node_entities_info_seq: t.sequence[NodeEntitiesInfo]

@dataclass
@annotate.final
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str

participant = DomainParticipant(int(sys.argv[1]))
latched = Qos(
    Policy.Reliability.Reliable(100_000_000), Policy.Durability.TransientLocal, Policy.History.KeepLast(1)
)
info = DataReader(participant, Topic(participant, "ros_discovery_info", ParticipantEntitiesInfo), latched)
state = DataReader(participant, Topic(participant, "rt/guidenav/state", String), latched)
participants = BuiltinDataReader(participant, BuiltinTopicDcpsParticipant)
publications = BuiltinDataReader(participant, BuiltinTopicDcpsPublication)
subscriptions = BuiltinDataReader(participant, BuiltinTopicDcpsSubscription)
seen = {"participants": {}, "endpoints": {}}
infos, states = {}, []  # the latest ros_discovery_info sample of each participant, by its gid

def gid(raw):
    return bytes(raw.data[:16]).hex()

def poll():
    for s in participants.take(50):
        if hasattr(s, "qos"):
            seen["participants"][s.key.bytes.hex()] = s.qos
    for reader in (publications, subscriptions):
        for s in reader.take(50):
            if hasattr(s, "topic_name"):
                seen["endpoints"][s.key.bytes.hex()] = (s.topic_name, s.qos)
    for s in info.take(10):
        if hasattr(s, "node_entities_info_seq"):
            infos[gid(s.gid)] = s
    states.extend(json.loads(s.data) for s in state.take(10) if hasattr(s, "data"))

def report(writers):
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline:
        poll()
        latest = infos.get(sys.argv[3])  # the participant under test; others may share the domain
        nodes = [n for n in (latest.node_entities_info_seq if latest else []) if n.node_name == "guidenav"]
        endpoints = [gid(g) for n in nodes for g in (*n.writer_gid_seq, *n.reader_gid_seq)]
        known = all(e in seen["endpoints"] for e in endpoints)
        # the latched state sample comes after matching, so wait for it too
        if nodes and len(nodes[0].writer_gid_seq) == writers and known and states:
            break
        time.sleep(0.02)
    if not nodes:
        print(json.dumps({"error": "no node entry from the participant", "gids": list(infos)}), flush=True)
        return
    node = nodes[0]
    owner = seen["participants"].get(gid(latest.gid))
    def topics(gids):
        return sorted(seen["endpoints"][gid(g)][0] for g in gids)
    autodispose = {}
    for g in node.writer_gid_seq:
        name, qos = seen["endpoints"][gid(g)]
        autodispose[name] = qos[Policy.WriterDataLifecycle].autodispose
    print(json.dumps({
        "nodes": [[n.node_namespace, n.node_name] for n in latest.node_entities_info_seq],
        "owner_user_data": None if owner is None else owner[Policy.Userdata].data.decode(),
        "owner_name": None if owner is None else owner[Policy.EntityName].name,
        "writers": topics(node.writer_gid_seq),
        "readers": topics(node.reader_gid_seq),
        "autodispose": autodispose,
        "states": states,
    }), flush=True)

report(int(sys.argv[2]))
sys.stdin.readline()
report(int(sys.argv[2]) - 1)
"""


@pytest.mark.timeout(60)
def test_the_process_is_one_ros2_node_owning_every_topic(dds_domain):
    config = TravellerTopicConfig(domain_id=dds_domain)
    robot = create_robot("ros2", {"domain_id": dds_domain, "wait_for_subscriber_s": 0.0})
    commands, events, state = (
        DdsTravellerCommands(config),
        DdsEventPublisher(config),
        DdsStatePublisher(config),
    )
    record = {name: None for name in STATE_FIELDS} | {"tick": 7, "wall_time_s": 1.8e9, "state": "tracking"}
    state.write(record)  # before the peer exists: the topic is latched, so the peer still gets it
    participant_gid = Participant(dds_domain).guid.bytes.hex()  # the one participant they share
    peer = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(GRAPH_READER), str(dds_domain), "3", participant_gid],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
    )
    try:
        first = json.loads(peer.stdout.readline() or "null")
        robot.close()  # its cmd_vel writer leaves the node's entry
        if peer.poll() is None:
            peer.stdin.write("next\n")
            peer.stdin.flush()
        second = json.loads(peer.stdout.readline() or "null")
        peer.wait(timeout=20)
    finally:
        if peer.poll() is None:
            peer.kill()
        stderr = peer.communicate()[1]
        for endpoint in (commands, events, state):
            endpoint.close()
    assert first is not None and second is not None, stderr[-1500:]
    assert "error" not in first, first
    assert first["nodes"] == [["/", "guidenav"]]
    assert first["owner_user_data"] == "enclave=/;" and first["owner_name"] == "guidenav"
    assert first["writers"] == ["rt/cmd_vel", "rt/guidenav/events", "rt/guidenav/state"]
    assert first["readers"] == ["rt/guidenav/traveller_command"]
    assert set(first["autodispose"].values()) == {False}  # as rmw: no dispose sample at exit
    assert first["states"][-1]["tick"] == 7 and first["states"][-1]["state"] == "tracking"
    assert second["writers"] == ["rt/guidenav/events", "rt/guidenav/state"]


@pytest.mark.parametrize(
    ("distro", "store", "size"), [("humble", "ROS2_HUMBLE", 24), ("jazzy", "ROS2_JAZZY", 16)]
)
def test_discovery_info_matches_each_distributions_definition(distro, store, size):
    # rosbags carries rmw_dds_common's .msg files per distribution, and its own CDR codec.
    typesys = pytest.importorskip("rosbags.typesys")
    assert gid_bytes(distro) == size
    types = discovery_types(size)
    gid = bytes(range(1, 17)) + bytes(size - 16)
    node = types.node("/", "guidenav", [types.gid(gid)], [types.gid(gid[::-1])])
    ours = types.participant(types.gid(gid), [node])
    typestore = typesys.get_typestore(getattr(typesys.Stores, store))
    theirs = typestore.deserialize_cdr(ours.serialize(), "rmw_dds_common/msg/ParticipantEntitiesInfo")
    assert bytes(theirs.gid.data) == gid
    (their_node,) = theirs.node_entities_info_seq
    assert (their_node.node_namespace, their_node.node_name) == ("/", "guidenav")
    assert bytes(their_node.reader_gid_seq[0].data) == gid
    assert bytes(their_node.writer_gid_seq[0].data) == gid[::-1]
    msgtype = "rmw_dds_common/msg/ParticipantEntitiesInfo"
    assert types.participant.deserialize(typestore.serialize_cdr(theirs, msgtype)) == ours


def test_ros_distro_picks_the_gid_size(monkeypatch):
    monkeypatch.delenv("ROS_DISTRO", raising=False)
    assert gid_bytes() == 24  # the Go2's Humble
    for distro, size in (("foxy", 24), ("humble", 24), ("iron", 16), ("jazzy", 16), ("rolling", 16)):
        monkeypatch.setenv("ROS_DISTRO", distro)
        assert gid_bytes() == size
    monkeypatch.setenv("ROS_DISTRO", "humble; rm -rf")
    with pytest.raises(GuideNavError, match="ROS_DISTRO"):
        gid_bytes()


def test_state_rows_carry_the_documented_columns():
    from guidenav.repeat.telemetry import TelemetryRow

    columns = set(TelemetryRow.__dataclass_fields__)
    assert set(STATE_FIELDS) <= columns and "wall_time_s" in columns
