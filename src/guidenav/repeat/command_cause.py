"""What limited each tick's command: the telemetry's ``cmd_reason`` (docs/TELEMETRY.md).

A command's own ``reason`` says who made it last (the path follower's law and tags, or the
safety layer's stop), which is not always what held it back: after the safety watchdog braked
for a stale camera between two ticks, the next command climbs back from that lower speed under
the acceleration limit while still carrying the follower's reason. ``CommandCause`` names one
cause per tick, from a short vocabulary:

- a stop the safety layer or the robot's own state holds: the stop's name (``stale``, ``lost``,
  ``paused``, ``arrived``, ``estop``, ``path_blocked``, ``obstacle``, ``robot_hold:REASON``, ...);
- a stop that ended but whose speed is still being regained (the command below the proposal):
  that stop's name, until the command reaches the proposal again;
- the live loop's long ticks (``slow_loop``) or a run of invalid poses (``invalid_pose``);
- otherwise the steering's own cause: ``follow`` (the law's speed), ``stop_ahead`` (braking for
  a stop point), ``route_end``, ``turn`` (a turn's speed cap), ``turn_to_path``, ``localizing``.

A tick without a fresh frame keeps the command it has, and the cause with it.
"""

from __future__ import annotations

from guidenav.types import Command

# the steering laws' own names: the law's speed, nothing slowed it
LAW_REASONS = ("pursuit", "polar", "follow")
# a command within this of the proposal has reached it (m/s, rad/s)
REACHED = 1e-3


def stop_name(reason: str) -> str:
    """A stop command's reason as a cause: the robot gate's ``robot: REASON`` is named as its
    event is (``robot_hold:REASON``)."""
    if reason.startswith("robot: "):
        return "robot_hold:" + reason.removeprefix("robot: ")
    return reason


def steering_cause(reason: str) -> str:
    """The steering's cause from a proposal's reason (``pursuit+turn_ahead+stop_ahead``): its
    last tag, or ``follow`` for a law's name alone."""
    last = reason.split("+")[-1].strip()
    return "follow" if last in LAW_REASONS or not last else last


class CommandCause:
    """Names what limited each command (see the module's docstring)."""

    def __init__(self) -> None:
        self._regaining: str | None = None  # the stop whose lost speed is being regained
        self._cause = "start"

    def name(
        self, proposal: Command | None, before: Command, last_sent: Command, sent: Command, stopping: bool
    ) -> str:
        """The cause of ``sent``. ``before``: the safety layer's last command just before this
        tick, which differs from ``last_sent`` (this caller's previous command) where the watchdog
        braked in between; ``stopping``: a stop condition holds (``SafetyDecision.stopping``)."""
        if stopping:
            cause = stop_name(sent.reason)
            self._regaining = cause if cause not in ("no_frame_yet", "start") else None
        elif before != last_sent:  # the watchdog braked between two ticks
            cause = stop_name(before.reason)
            self._regaining = cause
        elif "slow loop" in sent.reason:
            cause = "slow_loop"
        elif "invalid poses" in sent.reason:
            cause = "invalid_pose"
        elif proposal is None:
            cause = self._cause  # the command is held, and its cause with it
        elif self._regaining is not None and sent.v < proposal.v - REACHED:
            cause = self._regaining
        else:
            self._regaining = None
            cause = steering_cause(proposal.reason)
        self._cause = cause
        return cause

    def reset(self) -> None:
        self._regaining, self._cause = None, "start"
