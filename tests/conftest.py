"""Shared fixtures. Real evaluation data lives in ../shared/data (or $GUIDENAV_DATA)."""

from __future__ import annotations

import itertools
import os
import stat
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
# XFeat's exported ONNX models: one folder for the test processes, never the user's cache
_TEST_CACHE = Path(tempfile.gettempdir()) / f"guidenav-test-cache-{os.getuid()}"
os.environ.setdefault("GUIDENAV_CACHE", str(_TEST_CACHE))


def shared_data_dir() -> Path:
    return Path(os.environ.get("GUIDENAV_DATA", ROOT.parent / "shared" / "data"))


@pytest.fixture
def shared_data():
    """Return a function giving the path of one shared dataset, or skipping the test with a reason."""

    def get(name: str) -> Path:
        path = shared_data_dir() / name
        if not path.is_dir():
            pytest.skip(f"shared dataset {name} not found at {path} (set GUIDENAV_DATA)")
        return path

    return get


LOOPBACK_URI = (
    '<CycloneDDS><Domain Id="any"><General><Interfaces><NetworkInterface name="lo"/></Interfaces>'
    "</General></Domain></CycloneDDS>"
)
# One counter for every DDS test module: a participant of an earlier test can outlive it (the
# process keeps one per domain while anything holds it), so no two tests may share a domain.
_DOMAIN_SEQUENCE = itertools.count()


@pytest.fixture
def dds_domain(monkeypatch) -> int:
    """A domain id of this test's own, with Cyclone bound to the loopback interface."""
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK_URI)
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    monkeypatch.delenv("ROS_DISTRO", raising=False)  # Humble's gids, the default
    return 100 + (os.getpid() * 7 + next(_DOMAIN_SEQUENCE)) % 120


@pytest.fixture(scope="session")
def go2_domain() -> int:
    """One DDS domain for every Go2 test of a pytest run: the Unitree SDK joins a single domain
    per process. 220..231 keeps clear of the ros2 tests' ids, which may already exist here."""
    return 220 + os.getpid() % 12


@pytest.fixture
def owner_bits(monkeypatch):
    """Root may read and write anything, so as root ``os.access`` is made to answer from the
    owner's permission bits: the checks behave as they do for an ordinary user."""
    if os.geteuid() != 0:
        return
    real = os.access

    def access(path, mode, *args, **kwargs):
        if not real(path, os.F_OK):
            return False
        st_mode = os.stat(path).st_mode
        bits = ((os.R_OK, stat.S_IRUSR), (os.W_OK, stat.S_IWUSR), (os.X_OK, stat.S_IXUSR))
        return all(st_mode & bit for flag, bit in bits if mode & flag)

    monkeypatch.setattr(os, "access", access)


@pytest.fixture
def restore_modes():
    """chmod'ed paths get their write bit back, so that tmp_path can be removed."""
    paths = []
    yield paths
    for path in paths:
        path.chmod(0o755)
