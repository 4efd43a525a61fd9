"""The Unitree Go2's DDS side, shared by the ``go2`` robot and the ``go2:`` frame source.

The SDK joins one DDS domain per process (its ``ChannelFactory`` is a singleton), so
``init_unitree_channels`` opens it once and refuses a second, different request.

Why SDK clients and subscribers are made once and never deleted (``lasting_client``,
``SportStateFeed``): the SDK's ``Close`` drops a cyclonedds reader while a DDS thread may be
inside its Python listener, and every new client is a new reader and writer whose listeners
fire as the robot's services come and go. Cyclone's binding warns that deleting entities
around listener callbacks can deadlock. One client per service for the process, and a
``close()`` of ours that only detaches, keep the entities' lives as long as the process's.

Odometry: ``Go2Odometry`` reads the sport-mode state (``rt/sportmodestate``,
``unitree_go/SportModeState_``): ``position[0:2]`` in the robot's odom frame (metres) and the
IMU yaw ``imu_state.rpy[2]``; teach and repeat read it through ``latest()``.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from guidenav.config import check_ranges, setting
from guidenav.errors import GuideNavError
from guidenav.transport.participant import MAX_DOMAIN_ID, joined_domains
from guidenav.transport.unitree import import_unitree_sdk
from guidenav.types import Odometry

SPORT_STATE_TOPIC = "rt/sportmodestate"  # "rt/lf/sportmodestate" is the same state at a lower rate

_lock = threading.Lock()
_channels: tuple[int, str] | None = None
_clients: dict[str, Any] = {}
_feeds: dict[str, SportStateFeed] = {}


def init_unitree_channels(domain_id: int, network_interface: str) -> None:
    """Join the SDK's DDS domain once per process; a second, different request is an error, not a no-op."""
    global _channels
    if not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise GuideNavError(f"DDS domain id must be within 0..{MAX_DOMAIN_ID}, got {domain_id}")
    if domain_id in joined_domains() and _channels is None:
        raise GuideNavError(
            f"DDS domain {domain_id} was already joined by a ROS 2 interface of this process; open the Go2 "
            "robot and odometry before any ros2: source or DDS topic (the Unitree SDK must create the domain)"
        )
    import_unitree_sdk()
    from unitree_sdk2py.core.channel import ChannelFactoryInitialize

    wanted = (domain_id, network_interface)
    with _lock:
        if _channels is not None:
            if _channels != wanted:
                raise GuideNavError(
                    f"the Unitree SDK is already on DDS domain {_channels[0]} "
                    f"via interface {_channels[1]!r}; "
                    f"it cannot also join domain {domain_id} via {network_interface!r} in the same process"
                )
            return
        try:
            ChannelFactoryInitialize(domain_id, network_interface or None)
        except Exception as exc:  # the SDK raises a bare Exception after printing the DDS error
            raise GuideNavError(
                f"cannot open the Unitree DDS channels on domain {domain_id}, "
                f"interface {network_interface!r}: "
                f"{exc} (is network_interface the NIC wired to the Go2? see `ip link`)"
            ) from exc
        _channels = wanted


def lasting_client(service: str, make: Callable[[], Any]) -> Any:
    """The process's one SDK client for ``service`` (made by ``make`` and ``Init``-ed on first use).

    Callers set their own ``SetTimeout`` before each use; the client is never deleted (see above).
    """
    with _lock:
        client = _clients.get(service)
        if client is None:
            client = make()
            client.Init()
            _clients[service] = client
        return client


class SportStateFeed:
    """The newest sport-mode state on one topic, from the process's one SDK subscriber to it."""

    def __init__(self, topic: str) -> None:
        from unitree_sdk2py.core.channel import ChannelSubscriber
        from unitree_sdk2py.idl.unitree_go.msg.dds_ import SportModeState_

        self._arrived = threading.Condition()
        self.latest: tuple[Odometry, float] | None = None  # (pose, monotonic time it arrived)
        self._subscriber = ChannelSubscriber(topic, SportModeState_)
        self._subscriber.Init(self._on_state, 0)

    def _on_state(self, state: Any) -> None:
        x, y, yaw = float(state.position[0]), float(state.position[1]), float(state.imu_state.rpy[2])
        if math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw):
            with self._arrived:
                self.latest = (Odometry(x, y, yaw), time.monotonic())
                self._arrived.notify_all()

    def wait_for_state_after(self, since: float, timeout_s: float) -> bool:
        """True once a state has arrived after monotonic time ``since``, False after ``timeout_s``."""
        with self._arrived:
            return self._arrived.wait_for(
                lambda: self.latest is not None and self.latest[1] >= since, timeout=timeout_s
            )

    @classmethod
    def for_topic(cls, topic: str) -> SportStateFeed:
        with _lock:
            feed = _feeds.get(topic)
            if feed is None:
                feed = _feeds[topic] = cls(topic)
            return feed


@dataclass(frozen=True)
class Go2OdometryConfig:
    domain_id: int = 0
    network_interface: str = ""  # must match the robot's when both run in one process
    topic: str = SPORT_STATE_TOPIC
    # no sport-mode state within this long after opening -> error
    first_state_timeout_s: float = setting(3.0, gt=0)
    max_age_s: float = setting(0.5, gt=0)  # latest() returns None when the newest state is older than this


class Go2Odometry:
    """The Go2's own planar odometry, from its sport-mode state; ``latest()`` never blocks."""

    def __init__(self, config: Go2OdometryConfig | None = None) -> None:
        self.config = config or Go2OdometryConfig()
        check_ranges(self.config, "go2 odometry")
        init_unitree_channels(self.config.domain_id, self.config.network_interface)
        opened_at = time.monotonic()
        self._feed: SportStateFeed | None = SportStateFeed.for_topic(self.config.topic)
        if not self._feed.wait_for_state_after(opened_at, self.config.first_state_timeout_s):
            self.close()
            raise GuideNavError(
                f"no Go2 sport-mode state on {self.config.topic} "
                f"(DDS domain {self.config.domain_id}, interface "
                f"{self.config.network_interface!r}) within {self.config.first_state_timeout_s:g} s"
            )

    def latest(self) -> Odometry | None:
        """The newest odometry, or None when none has come for ``max_age_s`` (a stale pose is no pose)."""
        latest = self._feed.latest if self._feed is not None else None
        if latest is None or time.monotonic() - latest[1] > self.config.max_age_s:
            return None
        return latest[0]

    def close(self) -> None:
        """Detach; the feed's subscriber lives with the process (see the module's docstring)."""
        self._feed = None
