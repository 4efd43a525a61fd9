"""Evaluation code depends on the library, never on the CLI: the ``guidenav.eval`` modules are
imported one by one in a fresh interpreter, and none may load ``guidenav.commands``."""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys

import guidenav.eval

MODULES = sorted(
    info.name for info in pkgutil.walk_packages(guidenav.eval.__path__, prefix="guidenav.eval.")
)

# For each module in turn: import it, then name the CLI modules loaded so far. A fresh interpreter,
# because this test process may have imported the CLI already.
_PROBE = """
import importlib, json, sys
loaded = {}
for name in json.loads(sys.argv[1]):
    importlib.import_module(name)
    loaded[name] = sorted(m for m in sys.modules if m.split('.')[:2] == ['guidenav', 'commands'])
print(json.dumps(loaded))
"""


def test_no_evaluation_module_imports_the_cli():
    assert {"guidenav.eval.pose", "guidenav.eval.heading", "guidenav.eval.vpr"} <= set(MODULES)
    done = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(MODULES)], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    loaded = json.loads(done.stdout)
    first = next((name for name in MODULES if loaded[name]), None)
    assert first is None, f"{first} imports the CLI: {loaded[first]}"
