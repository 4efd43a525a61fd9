"""The QoS profiles rmw gives ROS 2 endpoints, which every GuideNav endpoint uses.

Endpoints only match when their QoS is compatible: the *default* profile (reliable, volatile,
keep-last 10) for commands and events, the *sensor data* profile (best effort, volatile,
keep-last 5) for camera streams, a latched one (transient local, keep-last 1) for state and
for the node entry on ``ros_discovery_info``, and rcl's own for ``/rosout``.
"""

from __future__ import annotations

from cyclonedds.qos import Policy, Qos
from cyclonedds.util import duration

# rmw_cyclonedds turns autodispose off on every writer: ROS 2 has no instances to dispose, and
# with it on, every reader would get a dispose sample when a writer goes away.
_NO_AUTODISPOSE = Policy.WriterDataLifecycle(autodispose=False)


def default_qos(depth: int = 10) -> Qos:
    """rmw's default profile: reliable, volatile, keep-last ``depth``."""
    return Qos(
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(depth),
        _NO_AUTODISPOSE,
    )


def latched_qos() -> Qos:
    """A state topic: reliable, transient local, keep-last 1, so a late subscriber gets the
    current value at once (what ROS 1 called latched; rmw's profile for ``/tf_static``)."""
    return Qos(
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1),
        _NO_AUTODISPOSE,
    )


def sensor_data_qos(depth: int = 5) -> Qos:
    """rmw's sensor data profile: best effort, volatile, keep-last ``depth``."""
    return Qos(
        Policy.Reliability.BestEffort,
        Policy.Durability.Volatile,
        Policy.History.KeepLast(depth),
        _NO_AUTODISPOSE,
    )


def rosout_qos() -> Qos:
    """rcl's ``/rosout`` profile (Humble on): reliable, transient local, keep-last 1000, each line
    kept for late readers 10 s (``rcl_qos_profile_rosout_default``)."""
    return Qos(
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1000),
        Policy.Lifespan(duration(seconds=10)),
        _NO_AUTODISPOSE,
    )
