"""The node's log on ``/rosout`` (``rcl_interfaces/msg/Log``), as every ROS 2 node has one.

``ros2 topic echo /rosout``, ``rqt_console`` and a bag of ``/rosout`` then show what GuideNav
said and warned about beside the other nodes' logs. ``RosoutPublisher.log`` publishes one line;
``capture`` also publishes the warnings and errors of Python's ``guidenav`` loggers (the levels
Python and rcl share: 10 debug, 20 info, 30 warn, 40 error, 50 fatal) for as long as the
publisher lives. The QoS is rcl's for ``/rosout`` (``transport.qos.rosout_qos``).
"""

from __future__ import annotations

import logging
import time

from guidenav.transport.msgs import Log, Time
from guidenav.transport.participant import Participant
from guidenav.transport.qos import rosout_qos

NODE_NAME = "guidenav"  # the node's logger name, as rcl names a node's logger after the node
INFO, WARN = logging.INFO, logging.WARNING  # rcl's levels are Python's numbers


class _Forward(logging.Handler):
    """Hands Python log records of ``WARN`` and above to a ``RosoutPublisher``."""

    def __init__(self, rosout: RosoutPublisher) -> None:
        super().__init__(level=WARN)
        self.rosout = rosout

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = record.getMessage()
        except (TypeError, ValueError):  # a bad format string: the raw message, not a lost line
            text = str(record.msg)
        level = min(record.levelno, logging.CRITICAL)
        self.rosout.log(
            level, text, record.created, record.name, record.pathname, record.funcName, record.lineno
        )


class RosoutPublisher:
    """Publishes the node's log lines on ``/rosout`` of ``domain_id``'s participant."""

    def __init__(self, domain_id: int | None = None) -> None:
        self._participant: Participant | None = Participant(domain_id)
        self._publication = self._participant.publication("rosout", Log, rosout_qos())
        self._handlers: list[tuple[logging.Logger, logging.Handler]] = []

    def log(
        self,
        level: int,
        text: str,
        stamp_s: float | None = None,
        name: str = NODE_NAME,
        file: str = "",
        function: str = "",
        line: int = 0,
    ) -> None:
        """One line at ``level`` (stamp: now where None)."""
        if self._participant is None:
            return
        stamp = Time.from_seconds(time.time() if stamp_s is None else stamp_s)
        self._publication.write(Log(stamp, level, name, text, file, function, max(0, line)))

    def capture(self, logger: str = "guidenav") -> None:
        """Forward ``logger``'s warnings and errors here until ``close``."""
        handler = _Forward(self)
        logging.getLogger(logger).addHandler(handler)
        self._handlers.append((logging.getLogger(logger), handler))

    def close(self) -> None:
        """Stop forwarding, give readers a moment to acknowledge the last lines, then leave."""
        for logger, handler in self._handlers:
            logger.removeHandler(handler)
        self._handlers.clear()
        if self._participant is None:
            return
        if self._publication.subscribers:
            self._publication.wait_for_acks(0.5)
        self._publication.close()
        self._participant = None
