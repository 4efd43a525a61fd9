"""A small folder of frames for end-to-end tests: a sideways pan over one random panorama."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def write_walk(folder: Path, n: int = 40, width: int = 64, height: int = 48) -> Path:
    """``n`` frames, each shifted 3 px along the panorama: every frame differs, and each is seen again."""
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    coarse = cv2.resize(rng.integers(0, 256, (6, 60, 3), dtype=np.uint8), (3 * n + width, height))
    pano = np.clip(coarse.astype(np.int16) + rng.integers(-25, 26, coarse.shape), 0, 255).astype(np.uint8)
    for i in range(n):
        cv2.imwrite(str(folder / f"frame{i:04d}.png"), pano[:, 3 * i : 3 * i + width])
    return folder
