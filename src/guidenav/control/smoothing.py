"""Acceleration limiting of body velocity commands.

The paper's trainers found the robot's motion abrupt through the rigid harness. A step in
v or w is felt directly by the traveller's hand, so every command that leaves the controller
and the safety layer is moved towards its target by at most a bounded change per tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from guidenav.types import Command

# Changes this close to the allowed step count as allowed, so clock round-off (0.1 s ticks that
# are 0.0999999 s apart) does not leave a 1e-15 m/s residue instead of a clean stop.
_ROUNDING = 1e-12


@dataclass(frozen=True)
class RateLimits:
    """Largest change per second of each axis.

    ``*_up`` applies when the magnitude grows (speeding up), ``*_down`` when it shrinks
    (slowing down): braking may be firmer than starting, a guide dog does the same.
    """

    accel_v: float  # m/s^2
    decel_v: float  # m/s^2
    accel_w: float  # rad/s^2
    decel_w: float  # rad/s^2


def _allowed_change(prev: float, target: float, up: float, down: float, dt: float) -> float:
    """Largest |change| of one axis in ``dt``; a sign flip counts as speeding up (the stricter case)."""
    shrinking = abs(target) <= abs(prev) and (prev * target >= 0.0)
    return (down if shrinking else up) * dt


def limit_axis(prev: float, target: float, up: float, down: float, dt: float) -> float:
    """One axis moved towards ``target`` by at most its limit in ``dt`` (``up`` when speeding up)."""
    allowed = _allowed_change(prev, target, up, down, max(0.0, dt))
    return prev + max(-allowed, min(allowed, target - prev))


def limit_rate(
    prev: Command, target: Command, dt: float, limits: RateLimits, reason: str | None = None
) -> Command:
    """Move ``prev`` towards ``target`` by the largest common fraction allowed on both axes.

    Scaling both axes by one fraction keeps the command on the straight line from ``prev``
    to ``target``: v and w arrive together, so the path curvature changes smoothly instead
    of the robot first turning on the spot and then driving off.
    """
    dt = max(0.0, dt)
    dv, dw = target.v - prev.v, target.w - prev.w
    fraction = 1.0
    for delta, allowed in (
        (dv, _allowed_change(prev.v, target.v, limits.accel_v, limits.decel_v, dt)),
        (dw, _allowed_change(prev.w, target.w, limits.accel_w, limits.decel_w, dt)),
    ):
        if abs(delta) > allowed + _ROUNDING:
            fraction = min(fraction, allowed / abs(delta))
    v, w = prev.v + fraction * dv, prev.w + fraction * dw
    if fraction == 1.0:  # land exactly on the target (no 1e-17 residue when stopping)
        v, w = target.v, target.w
    return Command(v, w, target.reason if reason is None else reason)


def scale_to_limits(v: float, w: float, v_max: float, w_max: float) -> tuple[float, float]:
    """Shrink (v, w) by one common factor until both are within their limits.

    Clipping each axis on its own would change the curvature w/v, i.e. the arc the robot
    drives; one factor keeps the arc and only slows down along it.
    """
    factor = max(abs(v) / v_max if v_max > 0 else math.inf, abs(w) / w_max if w_max > 0 else math.inf, 1.0)
    if not math.isfinite(factor):
        return 0.0, 0.0
    return v / factor, w / factor
