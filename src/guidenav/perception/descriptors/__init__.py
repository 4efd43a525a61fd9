"""Global image descriptors: image -> L2-normalised float32 vector.

Each backend is one module of this package, named as the backend, whose class registers itself
in ``DESCRIPTORS`` with a frozen dataclass of defaults (see ``guidenav.registry``). Only the
asked-for module is imported, so teaching with the thumbnail default never pays torch's
import; ``guidenav backends`` lists every one with its configuration.
"""

from __future__ import annotations

from typing import Any

from guidenav.perception.descriptors.base import DESCRIPTORS, GlobalDescriptor, normalise_rows

# The offline default, chosen by measurement (see `guidenav eval vpr`).
DEFAULT_DESCRIPTOR = "thumbnail"


def create_descriptor(name: str, overrides: dict[str, Any] | None = None) -> GlobalDescriptor:
    return DESCRIPTORS.create(name, overrides)


__all__ = ["DESCRIPTORS", "DEFAULT_DESCRIPTOR", "GlobalDescriptor", "create_descriptor", "normalise_rows"]
