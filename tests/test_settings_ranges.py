"""Every setting is range-checked where it is declared (``guidenav.config.setting``).

A property-based test feeds every registered configuration random ``--set`` values (NaN,
infinities, 0, negative and huge numbers, text): building it either gives a configuration
that passes its checks, or a one-line ``GuideNavError`` (exit 2 at the CLI), never any other
exception. Where building succeeds, the cheap stages are run once on it, so a bound that is
too loose shows up as an internal error here rather than on the robot.
"""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from guidenav.commands.teach import TeachBackends, build_teach_config
from guidenav.config import (
    Choice,
    bounds_of,
    check_ranges,
    dataclass_from_dict,
    merge,
    parse_overrides,
    registry_of,
    setting,
)
from guidenav.control.controller import ControlContext, Controller
from guidenav.errors import GuideNavError
from guidenav.localization.bayes_filter import FILTERS
from guidenav.mapping.map_store import KeyframeImageConfig
from guidenav.mapping.quality import assess
from guidenav.mapping.selection import DEFAULT_SELECTOR, SELECTORS, Candidate
from guidenav.mapping.teach import RecordConfig, TeachConfig
from guidenav.perception.descriptors import DEFAULT_DESCRIPTOR, DESCRIPTORS
from guidenav.perception.features import EXTRACTORS, MATCHERS
from guidenav.perception.pose_solvers import POSE_SOLVERS, SCALE_SOURCES
from guidenav.perception.relative_pose import PoseConfig
from guidenav.registry import Registry
from guidenav.runtime.announcer import ANNOUNCERS
from guidenav.runtime.pipeline import RepeatSettings, settings_from_dict
from guidenav.runtime.robots import ROBOTS
from guidenav.sources import SOURCES
from guidenav.types import Pose2D, PoseEstimate, ScaleSource

RNG = np.random.default_rng(0)
IMAGE = RNG.integers(0, 256, (48, 64, 3), dtype=np.uint8)
SMALLEST = RNG.integers(0, 256, (16, 16, 3), dtype=np.uint8)  # the smallest image the stages take


def _is_number(annotation: typing.Any) -> bool:
    if annotation in (int, float):
        return True
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        return len(args) == 1 and args[0] in (int, float)
    return False


def numeric_paths(cls: type, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Every int/float setting of ``cls``, nested sections included, as ``--set`` key paths."""
    hints = typing.get_type_hints(cls)
    out: list[tuple[str, ...]] = []
    for f in dataclasses.fields(cls):
        annotation = hints[f.name]
        registry = registry_of(f)
        if registry is not None and annotation is Choice:  # the default backend's own settings
            out += numeric_paths(registry.entry(f.default_factory().name).config_cls, (*prefix, f.name))
        elif dataclasses.is_dataclass(annotation):
            out += numeric_paths(annotation, (*prefix, f.name))
        elif _is_number(annotation):
            out.append((*prefix, f.name))
    return out


@dataclass(frozen=True)
class Tree:
    """One configuration as the user reaches it: its numeric keys and how the CLI builds it."""

    label: str
    paths: list[tuple[str, ...]]
    build: Callable[[dict], list[typing.Any]]  # the built configurations, or GuideNavError
    exercise: Callable[[list[typing.Any]], None] = lambda built: None

    def __repr__(self) -> str:  # the test id
        return self.label


def _finite(*values: float) -> None:
    assert all(math.isfinite(float(v)) for v in values), values


def _exercise_teach(built: list) -> None:
    config, selector_config, descriptor_config = built
    quality = assess(IMAGE, config.quality)
    _finite(quality.score, quality.sharpness)
    _exercise_selector(DEFAULT_SELECTOR)([selector_config])
    _exercise_descriptor(DEFAULT_DESCRIPTOR)([descriptor_config])


def _exercise_repeat(built: list) -> None:
    (settings_,) = built
    controller = Controller(settings_.controller)
    estimate = PoseEstimate(True, Pose2D(1.0, 0.3, 0.2), ScaleSource.ODOMETRY)
    for dt in (None, 0.1, 5.0):
        command = controller.command(estimate, ControlContext(dt_s=dt, yaw_ahead_rad=0.8))
        _finite(command.v, command.w)


def _exercise_descriptor(name: str) -> Callable[[list], None]:
    def run(built: list) -> None:
        if name != "thumbnail":  # the others load a network: their configs are only built here
            return
        vectors = DESCRIPTORS.entry(name).factory(built[0]).describe([IMAGE, SMALLEST])
        assert np.all(np.isfinite(vectors))

    return run


def _exercise_extractor(name: str) -> Callable[[list], None]:
    def run(built: list) -> None:
        if name != "orb":  # XFeat loads a network
            return
        extractor = EXTRACTORS.entry(name).factory(built[0])
        for image in (IMAGE, SMALLEST):
            extractor.extract(image)

    return run


def _exercise_matcher(name: str) -> Callable[[list], None]:
    def run(built: list) -> None:
        if name != "mnn":  # LighterGlue loads a network
            return
        from guidenav.perception.features import LocalFeatures

        d = RNG.standard_normal((20, 64)).astype(np.float32)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        f = LocalFeatures(RNG.random((20, 2)).astype(np.float32) * 60, d, np.ones(20, np.float32), (64, 48))
        MATCHERS.entry(name).factory(built[0]).match(f, f)

    return run


def _exercise_filter(name: str) -> Callable[[list], None]:
    def run(built: list) -> None:
        mode = FILTERS.entry(name).factory(built[0])
        n = 30
        positions = np.arange(n, dtype=float) * 1.5
        distances = RNG.random(n)
        with np.errstate(over="ignore"):  # a subnormal spread: its kernel is one tap, still finite
            belief = mode.start(distances)
            for odom in (None, 0.0, 0.7, 4.0):
                belief = mode.weigh(mode.predict(belief, odom, positions), RNG.random(n))
                assert np.all(np.isfinite(belief)) and belief.sum() == pytest.approx(1.0)

    return run


def _exercise_selector(name: str) -> Callable[[list], None]:
    def run(built: list) -> None:
        selector = SELECTORS.entry(name).factory(built[0])
        for i in range(5):
            d = RNG.standard_normal(16).astype(np.float32)
            selector.consider(Candidate(i, 0.5 * i, d / np.linalg.norm(d), None))

    return run


def _registry_trees(registry: Registry, exercise: Callable[[str], Callable[[list], None]] | None) -> list:
    trees = []
    for entry in registry.entries():
        name = entry.name
        trees.append(
            Tree(
                f"{registry.role} {name}",
                numeric_paths(entry.config_cls),
                lambda o, name=name: [registry.make_config(name, o)],
                exercise(name) if exercise else (lambda built: None),
            )
        )
    return trees


def _teach_build(overrides: dict) -> list:
    backends, config = build_teach_config(overrides)
    return [
        config,
        SELECTORS.make_config(backends.selector.name, backends.selector.settings),
        DESCRIPTORS.make_config(backends.descriptor.name, backends.descriptor.settings),
    ]


TEACH = Tree(
    "teach",
    numeric_paths(TeachConfig) + numeric_paths(TeachBackends),
    _teach_build,
    _exercise_teach,
)
REPEAT = Tree(
    "repeat",
    numeric_paths(RepeatSettings),
    lambda o: [settings_from_dict(o)],
    _exercise_repeat,
)
TREES = [
    TEACH,
    REPEAT,
    *_registry_trees(DESCRIPTORS, _exercise_descriptor),
    *_registry_trees(EXTRACTORS, _exercise_extractor),
    *_registry_trees(MATCHERS, _exercise_matcher),
    *_registry_trees(SELECTORS, _exercise_selector),
    *_registry_trees(FILTERS, _exercise_filter),
    *_registry_trees(ROBOTS, None),
    *_registry_trees(ANNOUNCERS, None),
    *_registry_trees(POSE_SOLVERS, None),
    *_registry_trees(SCALE_SOURCES, None),
    *_registry_trees(SOURCES, None),
]

# Values every numeric setting is tried with, one setting at a time.
EXTREMES = [
    "nan", "inf", "-inf", "0", "-0.0", "-1", "0.5", "1e300", "-1e300", "5e-324",
    str(2**31), str(2**63), str(-(10**30)), "1" + "0" * 400,
]  # fmt: skip
# What a user may type after ``--set key=``: YAML scalars and a few things that are not numbers.
SPECIALS = st.sampled_from(
    [
        *EXTREMES, "NaN", ".nan", ".inf", "-.inf", "1e999", "-1e999", "0.0", "1", "-4", "2", "100", "500",
        "1e-300", "true", "null", "abc", "[1, 2]", "{a: 1}",
    ]  # fmt: skip
)
VALUE_TEXT = st.one_of(
    SPECIALS,
    SPECIALS,
    st.integers(-(10**30), 10**30).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-3, 300).map(str),
)


def test_every_tree_has_numeric_settings_and_its_defaults_pass():
    assert {"teach", "repeat", "descriptor thumbnail", "filter mode odometry", "feature extractor orb"} <= {
        t.label for t in TREES
    }
    for tree in TREES:
        built = tree.build({})
        for config in built:
            check_ranges(config, tree.label)
        tree.exercise(built)


def _build_checked(tree: Tree, pairs: list[str]) -> None:
    """Build from ``--set`` pairs: a one-line GuideNavError, or a config that passes and runs."""
    try:
        built = tree.build(parse_overrides(pairs))
    except GuideNavError as exc:
        message = str(exc)
        assert message and "\n" not in message, pairs
        return
    for config in built:
        check_ranges(config, tree.label)  # what was built passes its own checks
    tree.exercise(built)


@pytest.mark.parametrize("tree", TREES, ids=repr)
def test_every_setting_refuses_or_survives_each_extreme_value(tree):
    for key in tree.paths:
        for text in EXTREMES:
            _build_checked(tree, [f"{'.'.join(key)}={text}"])


@pytest.mark.parametrize("tree", TREES, ids=repr)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_random_settings_build_a_valid_config_or_a_one_line_error(tree, data):
    if not tree.paths:
        return
    keys = data.draw(st.lists(st.sampled_from(tree.paths), min_size=1, max_size=3, unique=True))
    _build_checked(tree, [f"{'.'.join(key)}={data.draw(VALUE_TEXT)}" for key in keys])


def _declared(cls: type, name: str) -> bool:
    return any(f.name == name and bounds_of(f) is not None for f in dataclasses.fields(cls))


_PENDING = pytest.mark.xfail(
    reason="needs setting() bounds in mapping/map_store.py / mapping/teach.py (owned by another change)",
    strict=False,
)

NAMED = [
    ("teach", "descriptor.width=0", "width"),
    ("teach", "descriptor.width=-4", "width"),
    ("teach", "descriptor.patch=100", "patch"),
    ("teach", "quality.analysis_width=0", "analysis_width"),
    ("teach", "quality.min_sharpness=nan", "min_sharpness"),
    ("teach", "quality.max_clipped_fraction=2", "max_clipped_fraction"),
    pytest.param(
        "teach", "keyframe_images.max_width=0", "max_width",
        marks=[_PENDING] if not _declared(KeyframeImageConfig, "max_width") else [],
    ),
    pytest.param(
        "teach", "keyframe_images.jpeg_quality=500", "jpeg_quality",
        marks=[_PENDING] if not _declared(KeyframeImageConfig, "jpeg_quality") else [],
    ),
    pytest.param(
        "teach", "record.jpeg_quality=500", "jpeg_quality",
        marks=[_PENDING] if not _declared(RecordConfig, "jpeg_quality") else [],
    ),
    ("repeat", "controller.k_rho=nan", "k_rho"),
    ("repeat", "mount.height_m=nan", "height_m"),
    ("repeat", "mount.height_m=-1", "height_m"),
    ("repeat", "pipeline.torch_threads=0", "torch_threads"),
    ("repeat", "localizer.filter.delta=nan", "delta"),
    ("repeat", "measurement.pnp.min_matches=0", "min_matches"),
]  # fmt: skip


@pytest.mark.parametrize(("where", "pair", "key"), NAMED)
def test_the_settings_that_slipped_through_are_one_line_errors(where, pair, key):
    tree = TEACH if where == "teach" else REPEAT
    with pytest.raises(GuideNavError) as info:
        tree.build(parse_overrides([pair]))
    message = str(info.value)
    assert key in message and "\n" not in message, message


def test_one_key_of_a_backends_settings_keeps_its_other_defaults():
    """``--set pose.extractor.runtime=torch`` must not drop ``max_keypoints``: a map
    taught with 1024 points per keyframe would otherwise be refused at repeat."""
    default = PoseConfig().extractor
    config = dataclass_from_dict(PoseConfig, parse_overrides(["extractor.runtime=torch"]), "pose")
    assert config.extractor == Choice(default.name, {**default.settings, "runtime": "torch"})
    config = dataclass_from_dict(PoseConfig, {"extractor": {"max_keypoints": 256}}, "pose")
    assert config.extractor.settings["max_keypoints"] == 256
    # the same name given again is the same backend; another name starts from its own defaults
    config = dataclass_from_dict(PoseConfig, {"extractor": {"name": "xfeat", "runtime": "torch"}}, "pose")
    assert config.extractor.settings == {**default.settings, "runtime": "torch"}
    assert dataclass_from_dict(PoseConfig, {"extractor": "orb"}, "pose").extractor == Choice("orb")


@pytest.mark.parametrize(
    ("pairs", "message"),
    [
        (["pose.extractor=sift"], "pose.extractor: unknown feature extractor 'sift'"),
        (["pose.extractor.max_keypoint=5"], "pose.extractor: unknown setting(s) max_keypoint"),
        (["pose.extractor=orb", "pose.extractor.runtime=torch"], "unknown setting(s) runtime"),
        (["pose.min_matches=3", "pose.min_matches.x=1"], "pose.min_matches was already set to 3"),
        (["pose.solver=poselib", "pose.solver.yaw_window_deg=1"], "unknown setting(s) yaw_window_deg"),
        (["pose.scale_sources=[odometry, gps]"], "unknown scale source 'gps'"),
        (["localizer.filter.name="], "localizer.filter: the backend has no name"),
        (["pose.extractor.name.x=1"], "pose.extractor.name must be a backend's name, got {'x': 1}"),
        (["robot=[1, 2]"], "expected a backend name or a mapping"),
    ],
)
def test_a_bad_backend_choice_is_one_line_naming_it(pairs, message):
    with pytest.raises(GuideNavError) as info:
        settings_from_dict(parse_overrides(pairs))
    assert message in str(info.value) and "\n" not in str(info.value), str(info.value)


def test_a_backend_named_after_its_settings_keeps_them():
    """A backend's name and its settings given in either order make one choice: the name
    never replaces the settings given before it."""
    for pairs in (
        ["pose.solver.ransac_iterations=50", "pose.solver=poselib"],
        ["pose.solver=poselib", "pose.solver.ransac_iterations=50"],
    ):
        settings = settings_from_dict(parse_overrides(pairs))
        assert settings.pose.solver == Choice("poselib", {"ransac_iterations": 50})


KP500 = {"max_keypoints": 500}


@pytest.mark.parametrize(
    ("from_file", "pairs", "expected"),
    [
        ({"pose": {"extractor": "orb"}}, ["pose.extractor.max_keypoints=500"], Choice("orb", KP500)),
        ({"pose": {"extractor": {"max_keypoints": 500}}}, ["pose.extractor=xfeat"], Choice("xfeat", KP500)),
        ({"pose": {"extractor": {"name": "orb"}}}, ["pose.extractor=xfeat"], PoseConfig().extractor),
    ],
)
def test_a_config_file_and_set_combine_into_one_choice(from_file, pairs, expected):
    """A backend named in the config file and given a setting with ``--set`` (or the other way
    round) is one backend with that setting, as within ``--set`` alone."""
    assert settings_from_dict(merge(from_file, parse_overrides(pairs))).pose.extractor == expected


def test_every_learned_descriptor_refuses_a_zero_width():
    for name in DESCRIPTORS.names():
        with pytest.raises(GuideNavError, match="width"):
            DESCRIPTORS.make_config(name, {"width": 0})


def test_a_bound_reads_as_the_user_wrote_it():
    with pytest.raises(GuideNavError, match=r"^controller\.k_rho must be > 0, got nan$"):
        settings_from_dict({"controller": {"k_rho": "nan"}})
    with pytest.raises(GuideNavError, match=r"jpeg_quality must be between 1 and 100, got 500$"):

        @dataclass(frozen=True)
        class Demo:
            jpeg_quality: int = setting(60, ge=1, le=100)

        check_ranges(Demo(500), "demo")
    with pytest.raises(GuideNavError, match=r"^demo\.x must be a finite number, got inf$"):

        @dataclass(frozen=True)
        class Free:
            x: float = 0.0  # no bounds: finite is still required

        check_ranges(Free(math.inf), "demo")

    @dataclass(frozen=True)
    class Open:
        x: float = setting(1.0, gt=0, allow_inf=True)

    check_ranges(Open(math.inf), "demo")  # allowed where declared
    with pytest.raises(GuideNavError, match="got nan"):
        check_ranges(Open(math.nan), "demo")  # NaN never is


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "guidenav.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "GUIDENAV_DEBUG": ""},
    )


def _one_line_exit_2(proc: subprocess.CompletedProcess, *words: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    for word in words:
        assert word in lines[0], lines[0]


def test_the_cli_refuses_bad_settings_before_it_writes_or_reads_a_map(tmp_path):
    import cv2

    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(3):
        cv2.imwrite(str(frames / f"f{i}.png"), RNG.integers(0, 256, (48, 64, 3), dtype=np.uint8))
    out = tmp_path / "map.gnav"
    for pair in ("descriptor.width=0", "quality.analysis_width=0"):
        proc = _cli("teach", f"folder:{frames}", "--out", str(out), "--route", "r", "--quiet", "--set", pair)
        _one_line_exit_2(proc, pair.split("=")[0].split(".")[-1])
        assert not out.exists()  # no map file, so no route in it
    repeat = ("repeat", "--map", str(out), "--route", "r", "--source", f"folder:{frames}")
    proc = _cli(*repeat, "--set", "controller.k_rho=nan")
    _one_line_exit_2(proc, "controller.k_rho must be > 0, got nan")
    assert not out.exists()
