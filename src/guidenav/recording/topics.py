"""Names of a teach recording (``teach --record``): its topics and where its bag directory goes.

Kept apart from ``bag_writer`` so the CLI can show them in ``--help`` without loading the ROS
type store, which only recording and bag reading need.
"""

from __future__ import annotations

from pathlib import Path

# Re-teach a recording with ``bag:DIR#/camera/image_raw --odom-topic /odom``.
RECORD_IMAGE_TOPIC, RECORD_ODOM_TOPIC, RECORD_INFO_TOPIC = "/camera/image_raw", "/odom", "/camera/camera_info"


def bag_directory(path: str | Path) -> Path:
    """The bag directory for a path a user gave: ``RAW`` stays, ``RAW.mcap`` becomes ``RAW``
    (rosbags names the storage file after the directory, so that is ``RAW/RAW.mcap``, not
    ``RAW.mcap/RAW.mcap.mcap``)."""
    path = Path(path).expanduser()
    return path.with_suffix("") if path.suffix.lower() == ".mcap" else path
