"""Plumbing shared by the adapters of learned descriptors (DINOv3, CosPlace).

Only the user's local files are ever read: a checkpoint through ``torch.load(weights_only=True)``
(no pickle), and a local torch.hub directory through ``source="local"``. Nothing is downloaded.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import torch

from guidenav.errors import ModelWeightsError
from guidenav.perception.descriptors.base import normalise_rows

_IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
_IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)


def imagenet_batch(images: Sequence[np.ndarray], width: int, height: int) -> torch.Tensor:
    """RGB uint8 images -> (B, 3, height, width) float tensor, ImageNet-normalised."""
    rows = []
    for image in images:
        rgb = cv2.cvtColor(image, cv2.COLOR_GRAY2RGB) if image.ndim == 2 else image
        small = cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
        rows.append((small - _IMAGENET_MEAN) / _IMAGENET_STD)
    return torch.from_numpy(np.stack(rows)).permute(0, 3, 1, 2).contiguous()


def describe_batched(
    net: torch.nn.Module, images: Sequence[np.ndarray], width: int, height: int, batch_size: int, dim: int
) -> np.ndarray:
    """Run ``net`` (images -> (B, dim) vectors) in batches; unit float32 rows out."""
    if len(images) == 0:
        return np.zeros((0, dim), np.float32)
    out = []
    with torch.inference_mode():
        for start in range(0, len(images), batch_size):
            vectors = net(imagenet_batch(images[start : start + batch_size], width, height))
            out.append(vectors.reshape(vectors.shape[0], -1).float().numpy())
    rows = np.concatenate(out)
    if rows.shape[1] != dim:
        raise ModelWeightsError(f"the model returned {rows.shape[1]}-d vectors, expected {dim}")
    return normalise_rows(np.nan_to_num(rows, nan=0.0, posinf=0.0, neginf=0.0))


def load_checkpoint_into(net: torch.nn.Module, weights: Path, backend: str) -> None:
    """Load a plain state dict (optionally under a "state_dict"/"model" key) strictly into ``net``."""
    try:
        state = torch.load(weights, map_location="cpu", weights_only=True)
    except Exception as exc:  # a corrupt file or a pickled object that weights_only refuses
        raise ModelWeightsError(
            f"{backend}: cannot read {weights} as a weights-only checkpoint ({type(exc).__name__})"
        ) from exc
    for key in ("state_dict", "model"):
        if isinstance(state, dict) and isinstance(state.get(key), dict):
            state = state[key]
    if not isinstance(state, dict):
        raise ModelWeightsError(f"{backend}: {weights} does not hold a state dict")
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise ModelWeightsError(f"{backend}: {weights} does not fit the configured model ({first})") from exc
