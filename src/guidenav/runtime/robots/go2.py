"""The ``go2`` robot: the Unitree Go2 through ``unitree_sdk2py``'s sport service, plus its odometry.

Commands go through ``SportClient``: ``Move(vx, vy, vyaw)`` with vx = v, vy = 0, vyaw = w at
every control tick (a fire-and-forget RPC over the DDS topics ``rt/api/sport/request`` /
``response``), and ``StopMove()`` to stop, a call the sport service answers, so we know the
robot heard it. Opening the robot sends a ``StopMove`` first: the route starts from standing
still, and a robot that does not answer is a one-line error before anything moves.

Robot-side timeout we rely on: the sport service holds a ``Move`` velocity only briefly and
stops walking when no new ``Move`` arrives, about 1 s after the last one. Unitree does not
publish the figure; it is what SDK users observe (single ``Move`` calls walk for about a
second). So a process killed outright leaves the Go2 stopped within ~1 s, while a running
loop re-sends ``Move`` at its control rate (10 Hz) and never lets it lapse.

Odometry: ``Go2Odometry`` listens to the sport-mode state (``rt/sportmodestate``,
``unitree_go/SportModeState_``): ``position[0:2]`` in the robot's odom frame (metres) and the
IMU yaw ``imu_state.rpy[2]``; teach and repeat read it through ``latest()``.

The SDK joins one DDS domain per process (its ``ChannelFactory`` is a singleton), so robot and
odometry must agree on ``domain_id`` and ``network_interface``.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Any

from guidenav.config import check_ranges, setting
from guidenav.errors import GuideNavError
from guidenav.runtime.dds.participant import MAX_DOMAIN_ID, joined_domains
from guidenav.runtime.dds.unitree import import_unitree_sdk
from guidenav.runtime.robots.base import ROBOTS
from guidenav.types import Command, Odometry

log = logging.getLogger(__name__)

SPORT_STATE_TOPIC = "rt/sportmodestate"  # "rt/lf/sportmodestate" is the same state at a lower rate
GO2_MOVE_HOLD_S = 1.0  # how long the sport service keeps walking after the last Move (observed, see above)

_channels_lock = threading.Lock()
_channels: tuple[int, str] | None = None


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
    with _channels_lock:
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


@dataclass(frozen=True)
class Go2RobotConfig:
    domain_id: int = 0  # the Go2 talks on DDS domain 0
    network_interface: str = ""  # NIC wired to the Go2 (e.g. eth0, enp2s0); "": Cyclone picks one
    connect_timeout_s: float = setting(5.0, gt=0)  # the first StopMove must be answered within this long
    rpc_timeout_s: float = setting(1.0, gt=0)  # bound on every later SDK call (SportClient.SetTimeout)


class Go2Robot:
    name = "go2"
    command_timeout_s = GO2_MOVE_HOLD_S
    timeout_note = (
        "the Go2 sport service stops walking about 1 s after the last Move (observed behaviour; "
        "Unitree does not document the figure)"
    )

    def __init__(self, config: Go2RobotConfig | None = None) -> None:
        self.config = config or Go2RobotConfig()
        check_ranges(self.config, "robot go2")
        init_unitree_channels(self.config.domain_id, self.config.network_interface)
        from unitree_sdk2py.go2.sport.sport_client import SportClient

        self._client: Any = SportClient()
        self._client.SetTimeout(self.config.connect_timeout_s)
        self._client.Init()
        code = self._client.StopMove()
        if code != 0:
            raise GuideNavError(
                f"the Go2 sport service did not answer StopMove (SDK code {code}) on DDS domain "
                f"{self.config.domain_id}, interface {self.config.network_interface!r} within "
                f"{self.config.connect_timeout_s:g} s; "
                "is the robot on, in sport mode, and wired to that interface?"
            )
        self._client.SetTimeout(self.config.rpc_timeout_s)
        self._closed = False

    def _require_open(self) -> None:
        if self._closed:
            raise GuideNavError("robot go2: command sent after close()")

    def send(self, cmd: Command) -> None:
        self._require_open()
        v, w = cmd.v, cmd.w
        if not (math.isfinite(v) and math.isfinite(w)):
            # The safety layer never passes these on; at the boundary to hardware we still refuse.
            log.error("non-finite command (v=%r, w=%r) replaced by a stop", v, w)
            v = w = 0.0
        code = self._client.Move(float(v), 0.0, float(w))
        if code != 0:
            raise GuideNavError(
                f"the Go2 sport service is unreachable (Move returned SDK code {code}); "
                f"the robot stops by itself within about {GO2_MOVE_HOLD_S:g} s"
            )

    def stop(self) -> None:
        """StopMove, which the service answers; if the answer does not come, a zero Move as well."""
        self._require_open()
        code = self._client.StopMove()
        if code != 0:
            log.error("Go2 StopMove failed (SDK code %d); sending a zero Move as well", code)
            self._client.Move(0.0, 0.0, 0.0)

    def close(self) -> None:
        """Nothing to release: the SDK's DDS channels live as long as the process."""
        self._closed = True


@ROBOTS.register("go2", Go2RobotConfig, "Unitree Go2 via unitree_sdk2py SportClient Move/StopMove")
def _make(config: Go2RobotConfig) -> Go2Robot:
    return Go2Robot(config)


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
        from unitree_sdk2py.core.channel import ChannelSubscriber
        from unitree_sdk2py.idl.unitree_go.msg.dds_ import SportModeState_

        self._latest: tuple[Odometry, float] | None = None
        self._received = threading.Event()
        self._subscriber: Any = ChannelSubscriber(self.config.topic, SportModeState_)
        self._subscriber.Init(self._on_state, 0)
        if not self._received.wait(self.config.first_state_timeout_s):
            self.close()
            raise GuideNavError(
                f"no Go2 sport-mode state on {self.config.topic} "
                f"(DDS domain {self.config.domain_id}, interface "
                f"{self.config.network_interface!r}) within {self.config.first_state_timeout_s:g} s"
            )

    def _on_state(self, state: Any) -> None:
        x, y, yaw = float(state.position[0]), float(state.position[1]), float(state.imu_state.rpy[2])
        if math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw):
            self._latest = (Odometry(x, y, yaw), time.monotonic())
            self._received.set()

    def latest(self) -> Odometry | None:
        """The newest odometry, or None when none has come for ``max_age_s`` (a stale pose is no pose)."""
        latest = self._latest
        if latest is None or time.monotonic() - latest[1] > self.config.max_age_s:
            return None
        return latest[0]

    def close(self) -> None:
        if self._subscriber is not None:
            self._subscriber.Close()
            self._subscriber = None
