"""bench/repeat.py times the paper's pose stage too: Reloc3r from a local checkpoint (a stand-in)."""

from __future__ import annotations

import json

import pytest

from guidenav.errors import GuideNavError
from guidenav.eval.benchmarks.repeat import main, parse_variants


def test_the_timing_bench_runs_the_pipeline_on_reloc3r(shared_data, tmp_path, capsys):
    pytest.importorskip("torch")
    from reloc3r_stand_in import write_stand_in_hub

    nordland = shared_data("nordland_640x360_f900-950")
    hub = write_stand_in_hub(tmp_path / "hub")
    out = tmp_path / "bench.json"
    args = ["--scene", "nordland", "--teach", str(nordland / "summer"), "--repeat", str(nordland / "winter")]
    assert main([*args, "--runtimes", "onnx", "--weights", str(hub), "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["settings"]["pose"]["solver"]["name"] == "reloc3r"
    assert report["frames_timed"] > 0 and report["p95_ms"] > 0
    assert report["extraction_p95_ms"] is None  # no features in this pose stage, nothing timed alone
    assert (hub / "calls.txt").read_text().count("call") >= report["frames_timed"]
    assert "no feature extraction in this pose stage" in capsys.readouterr().out


def test_absent_reloc3r_weights_are_one_line_and_exit_2(shared_data, tmp_path, capsys):
    nordland = shared_data("nordland_640x360_f900-950")
    args = ["--scene", "nordland", "--teach", str(nordland / "summer"), "--repeat", str(nordland / "winter")]
    assert main([*args, "--weights", str(tmp_path / "none.pth")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not exist" in err[-1]


def test_parts_of_a_route_without_a_metric_path_are_one_line_and_exit_2(shared_data, capsys):
    nordland = shared_data("nordland_640x360_f900-950")
    args = ["--scene", "nordland", "--teach", str(nordland / "summer"), "--repeat", str(nordland / "winter")]
    assert main([*args, "--runtimes", "onnx", "--parts"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no metric path" in err[-1]


def test_a_variant_is_a_pipeline_of_its_own_timed_beside_the_runtime(shared_data, tmp_path):
    nordland = shared_data("nordland_640x360_f900-950")
    args = ["--scene", "nordland", "--teach", str(nordland / "summer"), "--repeat", str(nordland / "winter")]
    out = tmp_path / "bench.json"
    variant = ["--variant", "few:pose.extractor.max_keypoints=256", "--teach-set", "batch_size=4"]
    assert main([*args, "--runtimes", "onnx", *variant, "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["teach_settings"] == {"batch_size": 4}
    assert list(report["runtimes"]) == ["onnx", "few"] and report["runtime"] == "onnx"
    assert report["variants"] == {"few": {"pose": {"extractor": {"max_keypoints": 256}}}}
    assert report["runtimes"]["few"]["frames_timed"] == report["runtimes"]["onnx"]["frames_timed"] > 0


def test_variants_merge_by_name_and_a_runtime_name_is_refused():
    variants = parse_variants(["a:pipeline.torch_threads=2", "a:pose.extractor.threads=2"], ("onnx",))
    assert variants == {"a": {"pipeline": {"torch_threads": 2}, "pose": {"extractor": {"threads": 2}}}}
    for bad in ("onnx:pipeline.torch_threads=2", "nosetting", ":a=1"):
        with pytest.raises(GuideNavError, match="--variant"):
            parse_variants([bad], ("onnx",))


def test_a_wrong_teach_setting_is_one_line_and_exit_2_before_any_teaching(capsys):
    assert main(["--teach-set", "structure.extractor.max_keypoint=512"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown setting(s) max_keypoint" in err[-1]
