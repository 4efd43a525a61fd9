"""The optional extras: what a robot does not need, installed with ``pip install 'guidenav[NAME]'``.

``pip install guidenav`` installs what teach and repeat need on a robot. The simulator, the map
review page and the experiments' plots pull in MuJoCo, a web server and matplotlib, so each is
an extra, and the code that needs one imports it only when it runs. A command whose extra is
missing says so in one line, naming the extra, as the registry does for an unavailable backend.
"""

from __future__ import annotations

import importlib
import importlib.util
from types import ModuleType

from guidenav.errors import GuideNavError

# extra -> (what needs it, the modules it provides); pyproject.toml's [project.optional-dependencies]
EXTRAS: dict[str, tuple[str, tuple[str, ...]]] = {
    "sim": ("the simulator", ("mujoco", "imageio", "matplotlib")),
    "review": ("the map review page", ("starlette", "uvicorn", "jinja2", "psutil")),
    "eval": ("the experiments' plots", ("matplotlib",)),
}


class MissingExtraError(GuideNavError):
    """An optional extra is not installed; the message says which and how to install it."""


def _message(extra: str, missing: str) -> str:
    what = EXTRAS[extra][0]
    return f"{what} needs the [{extra}] extra ({missing} is not installed): pip install 'guidenav[{extra}]'"


def require(extra: str) -> None:
    """Fail at a command's start, before any work, when a module of ``extra`` is not installed."""
    for module in EXTRAS[extra][1]:
        if importlib.util.find_spec(module) is None:
            raise MissingExtraError(_message(extra, module))


def load(module: str, extra: str) -> ModuleType:
    """Import ``module`` of ``extra`` where it is first needed, or raise the one-line message."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(_message(extra, module.split(".")[0])) from exc
