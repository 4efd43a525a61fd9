"""Importing ``unitree_sdk2py`` (the ``unitree-sdk2`` 1.0.1 wheel) despite its packaging bug.

The wheel's ``unitree_sdk2py/__init__.py`` runs ``from . import idl, utils, core, rpc, go2, b2``
but ships no ``b2`` package, so a plain ``import unitree_sdk2py`` fails with ImportError even
though everything the Go2 needs (``core``, ``rpc``, ``go2``, ``idl``) is there. When, and only
when, the installed SDK really lacks ``b2``, we register an empty placeholder module under that
name before the first import; an SDK that ships ``b2`` is imported untouched. Nothing of ours
uses ``b2`` (it is the B2 robot's API), so the placeholder is never read.

The SDK is installed with ``--no-deps`` because it pins its own cyclonedds; the 0.10 check in
``guidenav.transport`` (imported first) makes sure the binding it finds is the right one.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types
from pathlib import Path

from guidenav.errors import GuideNavError

SDK = "unitree_sdk2py"


def import_unitree_sdk() -> types.ModuleType:
    """The ``unitree_sdk2py`` package, importable even from the 1.0.1 wheel; absent SDK: GuideNavError."""
    if SDK in sys.modules:
        return sys.modules[SDK]
    spec = importlib.util.find_spec(SDK)  # a top-level lookup does not execute the package
    if spec is None or not spec.submodule_search_locations:
        raise GuideNavError(
            "the Go2 interface needs the Unitree SDK: "
            "pip install --no-deps unitree-sdk2==1.0.1 (see `make install`)"
        )
    has_b2 = any((Path(location) / "b2").is_dir() for location in spec.submodule_search_locations)
    if not has_b2 and f"{SDK}.b2" not in sys.modules:
        placeholder = types.ModuleType(
            f"{SDK}.b2", "Placeholder for the B2 API missing from the unitree-sdk2 wheel."
        )
        sys.modules[f"{SDK}.b2"] = placeholder
    try:
        return importlib.import_module(SDK)
    except ImportError as exc:
        raise GuideNavError(f"the Unitree SDK ({SDK}) is installed but cannot be imported: {exc}") from exc
