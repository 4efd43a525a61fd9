"""``guidenav eval vpr`` on a tiny folder of the shared-data layout, and its loaders."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from guidenav.cli import main
from guidenav.errors import GuideNavError
from guidenav.eval.vpr import DescriptorSpec, RepeatOdometry, recall_hits
from guidenav.eval.vpr_datasets import load_corridor, load_nordland_64x32


def write_route(folder, n: int, seed: int, noise: float) -> None:
    """n places along a synthetic route; ``noise`` makes a second traversal differ from the first."""
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    places = rng.integers(0, 255, (n, 8, 16, 3)).astype(np.float32)
    jitter = np.random.default_rng(seed).normal(0, noise, places.shape)
    for i, place in enumerate(np.clip(places + jitter, 0, 255).astype(np.uint8)):
        image = cv2.resize(place, (64, 32), interpolation=cv2.INTER_NEAREST)
        cv2.imwrite(str(folder / f"images-{i:05d}.png"), image)


@pytest.fixture
def data_root(tmp_path):
    base = tmp_path / "nordland_640x360_f900-950"
    write_route(base / "summer", 12, seed=1, noise=0.0)
    write_route(base / "winter", 12, seed=2, noise=20.0)
    return tmp_path


def test_eval_vpr_writes_rows_for_every_filter_mode(data_root, tmp_path, capsys):
    out = tmp_path / "vpr.json"
    code = main(
        [
            "eval",
            "vpr",
            "--data",
            str(data_root),
            "--datasets",
            "nordland_640x360",
            "--descriptors",
            "thumbnail",
            "--json",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    rows = json.loads(out.read_text())["rows"]
    assert {r["filter"] for r in rows} == {"single", "placenav", "odometry"}
    for r in rows:
        assert set(r) >= {
            "dataset",
            "descriptor",
            "filter",
            "default",
            "recall_at_1",
            "recall_at_5",
            "tolerance",
        }
        assert 0.0 <= r["recall_at_1"] <= r["recall_at_5"] <= 1.0
    defaults = [r for r in rows if r["default"]]
    assert [(r["filter"], r["mismatch"], r["oracle_spacing"]) for r in defaults] == [("odometry", 0.1, False)]
    odometry_rows = [r for r in rows if r["filter"] == "odometry"]
    assert [r["mismatch"] for r in odometry_rows] == [0.0, 0.0, 0.05, 0.1, 0.2]
    assert [r["oracle_spacing"] for r in odometry_rows] == [True, False, False, False, False]
    single = next(r for r in rows if r["filter"] == "single")
    assert single["recall_at_1"] == 1.0  # mild noise on distinct places: single frames already succeed
    assert single["mismatch"] is None and single["odometry"].startswith("ignored")
    printed = capsys.readouterr().out
    assert "| nordland_640x360 | thumbnail | odometry | oracle spacing |" in printed
    assert "| nordland_640x360 | thumbnail | odometry | spacing x(1 +- 10%), 5% noise per step |" in printed


def test_the_repeat_odometry_is_scaled_and_noisy_and_repeatable():
    steps = RepeatOdometry(0.1, -1, 0.05).steps(2.0, 4000)
    assert steps.mean() == pytest.approx(1.8, rel=0.01) and steps.std() == pytest.approx(0.09, rel=0.1)
    assert np.array_equal(steps, RepeatOdometry(0.1, -1, 0.05).steps(2.0, 4000))
    oracle = RepeatOdometry(0.0, 1, 0.0)
    assert oracle.oracle and np.array_equal(oracle.steps(2.0, 3), [2.0, 2.0, 2.0])


def test_missing_data_is_one_line_and_exit_code_2(tmp_path, capsys):
    code = main(["eval", "vpr", "--data", str(tmp_path), "--datasets", "corridor", "--quiet"])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert "not found" in err and len(err.splitlines()) == 1


def test_bad_descriptor_spec_is_an_error():
    with pytest.raises(GuideNavError):
        DescriptorSpec.parse("xfeat:pooling")
    spec = DescriptorSpec.parse("xfeat:pooling=vlad,vlad_clusters=8")
    assert spec.name == "xfeat" and spec.overrides == {"pooling": "vlad", "vlad_clusters": 8}


def test_recall_hits_counts_top1_and_top5():
    scores = np.array([0.1, 0.9, 0.5, 0.4, 0.3, 0.2, 0.8])
    assert recall_hits(scores, frozenset({1}), 5) == (True, True)
    assert recall_hits(scores, frozenset({3}), 5) == (False, True)
    assert recall_hits(scores, frozenset({0}), 5) == (False, False)


def test_shared_loaders_read_tolerances(shared_data):
    corridor = load_corridor(shared_data("corridor_vprbench").parent)
    assert len(corridor.query_paths) == len(corridor.correct) == 111
    assert corridor.correct[0] == frozenset({0, 1, 2}) and "±2" in corridor.tolerance
    nordland = load_nordland_64x32(shared_data("nordland_64x32_timquelch").parent)
    assert len(nordland.map_paths) == 3576 and nordland.correct[5] == frozenset({4, 5, 6})
