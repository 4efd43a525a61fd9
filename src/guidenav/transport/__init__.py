"""ROS 2 and Unitree interfaces over plain DDS, with no ROS install.

ROS 2 on ``rmw_cyclonedds`` is DDS with a naming convention (topic ``/cmd_vel`` is the DDS
topic ``rt/cmd_vel``, type ``geometry_msgs/msg/Twist`` is ``geometry_msgs::msg::dds_::Twist_``)
and plain CDR, so the ``cyclonedds`` Python binding and hand-written type definitions are
enough to talk to ROS 2 nodes and to the Unitree Go2, whose SDK speaks the same DDS.

Only the 0.10.x binding interoperates with ROS 2 Humble/Jazzy's rmw_cyclonedds, the Go2 and
unitree_sdk2py; the 11.x wheel speaks a newer protocol revision they ignore. Importing this
package therefore checks the installed binding first and refuses, in one line, anything else.
"""

from __future__ import annotations

from importlib import metadata

from guidenav.errors import GuideNavError

SUPPORTED_CYCLONEDDS = "0.10."


def _require_cyclonedds_010() -> None:
    try:
        version = metadata.version("cyclonedds")
    except metadata.PackageNotFoundError:
        raise GuideNavError(
            "the ROS 2 / Go2 interfaces need the cyclonedds 0.10 Python binding: "
            "run `make install` (scripts/install_cyclonedds.sh builds it against Debian's cyclonedds-dev)"
        ) from None
    if not version.startswith(SUPPORTED_CYCLONEDDS):
        raise GuideNavError(
            f"cyclonedds {version} is installed, but ROS 2 Humble/Jazzy and the Go2 use Cyclone DDS 0.10.x: "
            "reinstall it with scripts/install_cyclonedds.sh"
        )


_require_cyclonedds_010()
