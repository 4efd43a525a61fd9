"""docs/RESULTS.md is what its JSONs say: rendered from docs/results/ alone, each JSON stamped.

A figure typed into RESULTS.md by hand, or a JSON replaced without rendering the page again
(``python experiments/results.py --render``), fails here; so does a results folder that grows
back into a notebook."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# 25 at the house's tidy-up (the trials then went into one trials.json); issue 31's before table
# of four more condition sets and issue 32's review bench took one each
MAX_RESULT_FILES = 26


def _results_module():
    spec = importlib.util.spec_from_file_location("experiments_results", ROOT / "experiments" / "results.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


results = _results_module()


def test_results_md_is_rendered_from_its_jsons():
    committed = (ROOT / "docs" / "RESULTS.md").read_text()
    assert committed == results.render_markdown(), (
        "docs/RESULTS.md differs from its JSONs: run `python experiments/results.py --render`"
    )


@pytest.mark.parametrize("result", results.RESULTS, ids=[r.name for r in results.RESULTS])
def test_every_result_has_its_json_with_a_commit_stamp(result):
    path = ROOT / "docs" / "results" / result.json
    assert path.is_file(), f"{result.name}: {path} is missing"
    found = results.stamp(json.loads(path.read_text()))
    assert found is not None and len(found[0]) >= 7, f"{result.name}: {path.name} names no commit"
    writes_it = f"docs/results/{result.json}" in result.command or result.from_stdout is not None
    assert writes_it, f"{result.name}: its command does not write {result.json}"


def test_every_result_name_and_json_is_unique():
    assert len({r.name for r in results.RESULTS}) == len(results.RESULTS)
    assert len({r.json for r in results.RESULTS}) == len(results.RESULTS)


def test_the_results_folder_stays_small():
    files = sorted(p.name for p in (ROOT / "docs" / "results").iterdir())
    assert len(files) <= MAX_RESULT_FILES, f"docs/results/ holds {len(files)} files: {files}"


def test_a_json_without_a_commit_has_no_stamp():
    assert results.stamp({"rows": []}) is None
    assert results.stamp({"commit": {"commit": "abc1234def", "dirty": True}}) == ("abc1234def", True)
    assert results.stamp({"commit": "abc1234def", "dirty": False}) == ("abc1234def", False)


def test_the_demo_table_is_read_from_what_the_demo_prints():
    printed = "demo: teaching ...\n| route | turns |\n|---|---|\n| demo | 6/6 |\n\nreport: demo_out/r.html\n"
    payload = results.demo_from_stdout(printed)
    assert results.render_demo(payload) == ["| route | turns |", "|---|---|", "| demo | 6/6 |"]
    with pytest.raises(SystemExit):
        results.demo_from_stdout("demo: no table\n")
