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

The DDS side (joining the domain, the one ``SportClient`` of the process, and the Go2's
odometry) is in ``guidenav.transport.go2``, shared with the ``go2:`` frame source; robot and
odometry must agree on ``domain_id`` and ``network_interface``.
"""

from __future__ import annotations

import importlib.util
import logging
import math
from dataclasses import dataclass
from typing import Any

from guidenav.config import check_ranges, setting
from guidenav.errors import GuideNavError
from guidenav.runtime.robots.base import ROBOTS
from guidenav.transport.go2 import init_unitree_channels, lasting_client
from guidenav.types import Command

log = logging.getLogger(__name__)

# Listed as unavailable by `guidenav backends` where the SDK is absent, rather than failing later.
if importlib.util.find_spec("unitree_sdk2py") is None:
    raise ImportError("the Go2 needs the Unitree SDK: pip install --no-deps unitree-sdk2==1.0.1")

GO2_MOVE_HOLD_S = 1.0  # how long the sport service keeps walking after the last Move (observed, see above)


@dataclass(frozen=True)
class Go2RobotConfig:
    domain_id: int = 0  # the Go2 talks on DDS domain 0
    network_interface: str = ""  # NIC wired to the Go2 (e.g. eth0, enp2s0); "": Cyclone picks one
    connect_timeout_s: float = setting(5.0, gt=0)  # the first StopMove must be answered within this long
    rpc_timeout_s: float = setting(1.0, gt=0)  # bound on every later SDK call (SportClient.SetTimeout)


@ROBOTS.register(Go2RobotConfig, "Unitree Go2 via unitree_sdk2py SportClient Move/StopMove")
class Go2Robot:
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

        self._client: Any = lasting_client("sport", SportClient)
        self._client.SetTimeout(self.config.connect_timeout_s)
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
        """Nothing to release: the SDK's client lives as long as the process (see transport.go2)."""
        self._closed = True
