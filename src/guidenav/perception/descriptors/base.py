"""The GlobalDescriptor contract shared by every backend."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from guidenav.registry import Registry, config_hash


@runtime_checkable
class GlobalDescriptor(Protocol):
    """Turns RGB uint8 images into L2-normalised float32 rows, deterministically.

    ``name`` and ``config`` identify the backend; ``fingerprint()`` is stored in the map file
    so that a route is never localised with descriptors computed another way.
    """

    name: str
    config: Any

    @property
    def dim(self) -> int: ...

    def describe(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """(N, dim) float32, each row of unit L2 norm."""
        ...


def fingerprint(descriptor: GlobalDescriptor) -> str:
    return config_hash(descriptor.name, descriptor.config)


def normalise_rows(x: np.ndarray) -> np.ndarray:
    """Unit L2 rows in float32; an all-zero row (a black frame) stays finite."""
    x = np.asarray(x, dtype=np.float32)
    norms = np.linalg.norm(x, axis=1, keepdims=True)
    return (x / np.maximum(norms, 1e-12)).astype(np.float32)


DESCRIPTORS: Registry[GlobalDescriptor] = Registry("descriptor", package="guidenav.perception.descriptors")
