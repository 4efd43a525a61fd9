"""The DDS tests' domains: one per test, unique within the process, on the loopback interface."""

from __future__ import annotations

import itertools
import os

import pytest

LOOPBACK_URI = (
    '<CycloneDDS><Domain Id="any"><General><Interfaces><NetworkInterface name="lo"/></Interfaces>'
    "</General></Domain></CycloneDDS>"
)
# One counter for every test module: a participant of an earlier test can outlive it (the
# process keeps one per domain while anything holds it), so no two tests may share a domain.
_DOMAIN_SEQUENCE = itertools.count()


@pytest.fixture
def dds_domain(monkeypatch) -> int:
    """A domain id of this test's own, with Cyclone bound to the loopback interface."""
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK_URI)
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    monkeypatch.delenv("ROS_DISTRO", raising=False)  # Humble's gids, the default
    return 100 + (os.getpid() * 7 + next(_DOMAIN_SEQUENCE)) % 120
