"""``guidenav backends`` and the registry pattern: a backend is one file, found by its name."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

import guidenav.perception.descriptors as descriptors_package
from guidenav.cli import main
from guidenav.errors import GuideNavError
from guidenav.perception.descriptors import DESCRIPTORS, create_descriptor
from guidenav.registry import Registry

TOY = '''
"""A toy global descriptor: the mean colour, to show that a backend is one file."""

from dataclasses import dataclass

import numpy as np

from guidenav.config import setting
from guidenav.perception.descriptors.base import DESCRIPTORS


@dataclass(frozen=True)
class ToyConfig:
    gain: float = setting(2.0, gt=0)


@DESCRIPTORS.register(ToyConfig, "mean colour (a test's toy)")
class ToyDescriptor:
    def __init__(self, config: ToyConfig) -> None:
        self.config = config
        self.dim = 3

    def describe(self, images):
        rows = np.array([image.reshape(-1, 3).mean(axis=0) for image in images], np.float32)
        rows *= self.config.gain
        return rows / np.linalg.norm(rows, axis=1, keepdims=True)
'''


def test_every_family_is_listed_with_its_defaults(capsys):
    assert main(["backends"]) == 0
    out = capsys.readouterr().out
    assert "thumbnail  (default): patch-normalised" in out and "width=32, height=16, patch=8" in out
    for heading in ("global descriptors", "local feature extractors", "local feature matchers",
                    "keyframe selectors", "filter modes", "robots", "announcers"):
        assert f"{heading} (" in out
    assert "odometry  (default)" in out and "adaptive  (default)" in out and "null  (default)" in out


def test_one_family_alone(capsys):
    assert main(["backends", "robot"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("robots (repeat --robot):") and "descriptors" not in out


def test_a_new_backend_is_one_file(tmp_path, monkeypatch, capsys):
    # The toy lives in a folder of its own, put on the package's search path: the same as
    # dropping toy.py into src/guidenav/perception/descriptors/, and nothing else is edited.
    (tmp_path / "toy.py").write_text(textwrap.dedent(TOY))
    monkeypatch.setattr(descriptors_package, "__path__", [*descriptors_package.__path__, str(tmp_path)])
    monkeypatch.setattr(DESCRIPTORS, "_entries", dict(DESCRIPTORS._entries))  # undone after the test
    monkeypatch.delitem(__import__("sys").modules, "guidenav.perception.descriptors.toy", raising=False)
    descriptor = create_descriptor("toy", {"gain": 3.0})
    assert descriptor.name == "toy" and descriptor.config.gain == 3.0
    vector = descriptor.describe([np.full((4, 4, 3), 7, np.uint8)])
    assert vector.shape == (1, 3) and np.allclose(np.linalg.norm(vector), 1.0)
    assert main(["backends", "descriptor"]) == 0
    out = capsys.readouterr().out
    assert "toy: mean colour (a test's toy)" in out and "gain=2.0" in out
    with pytest.raises(GuideNavError, match="gain must be > 0"):
        create_descriptor("toy", {"gain": 0.0})


def test_unknown_and_unavailable_names_are_one_line_errors(tmp_path, monkeypatch):
    (tmp_path / "__init__.py").write_text("")
    (tmp_path / "needs_extra.py").write_text("import a_package_that_is_not_installed\n")
    monkeypatch.syspath_prepend(str(tmp_path.parent))
    registry: Registry = Registry("gadget", package=tmp_path.name)
    with pytest.raises(GuideNavError, match=r"^gadget 'needs_extra' is not available: No module named"):
        registry.entry("needs_extra")
    with pytest.raises(GuideNavError, match=r"^unknown gadget 'nope'; choose one of: needs_extra$"):
        registry.entry("nope")
    assert registry.entries() == []


def test_a_name_is_registered_once():
    registry: Registry = Registry("gadget")

    class Config:
        pass

    @registry.register(Config, "first", name="twice")
    class First:
        pass

    with pytest.raises(ValueError, match="registered twice"):

        @registry.register(Config, "second", name="twice")
        class Second:
            pass
