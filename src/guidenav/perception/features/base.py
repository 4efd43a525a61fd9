"""The local-feature vocabulary: what an extractor returns and what a matcher returns.

Extractors and matchers are separate registries so that one set of keyframe features (cached
once per map load) can be matched by any matcher, and ORB needs no torch at all.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from guidenav.errors import GuideNavError
from guidenav.registry import Registry


@dataclass(frozen=True)
class LocalFeatures:
    """Sparse features of one image.

    ``keypoints`` are (N, 2) float32 (x, y) in pixels of the image that was given to the
    extractor; ``descriptors`` are (N, D) float32 (unit rows) or uint8 (binary, ORB);
    ``scores`` are (N,) float32 detector confidences; ``image_size`` is (width, height).
    """

    keypoints: np.ndarray
    descriptors: np.ndarray
    scores: np.ndarray
    image_size: tuple[int, int]

    def __len__(self) -> int:
        return int(self.keypoints.shape[0])

    @staticmethod
    def empty(image_size: tuple[int, int], dim: int = 64, dtype: Any = np.float32) -> LocalFeatures:
        return LocalFeatures(
            np.zeros((0, 2), np.float32), np.zeros((0, dim), dtype), np.zeros((0,), np.float32), image_size
        )


@dataclass(frozen=True)
class Matches:
    """Correspondences between two feature sets: indices into each, and a similarity in [0, 1]."""

    index0: np.ndarray  # (M,) int64 into features0
    index1: np.ndarray  # (M,) int64 into features1
    scores: np.ndarray  # (M,) float32, higher is better

    def __len__(self) -> int:
        return int(self.index0.shape[0])

    def points(self, features0: LocalFeatures, features1: LocalFeatures) -> tuple[np.ndarray, np.ndarray]:
        """Matched pixel coordinates, (M, 2) float64 each."""
        return (
            features0.keypoints[self.index0].astype(np.float64),
            features1.keypoints[self.index1].astype(np.float64),
        )

    @staticmethod
    def empty() -> Matches:
        return Matches(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.float32))


@runtime_checkable
class FeatureExtractor(Protocol):
    name: str
    config: Any

    def extract(self, image: np.ndarray) -> LocalFeatures:
        """Features of one RGB uint8 (H, W, 3) or grayscale (H, W) image."""
        ...


@runtime_checkable
class FeatureMatcher(Protocol):
    name: str
    config: Any

    def match(self, features0: LocalFeatures, features1: LocalFeatures) -> Matches: ...


EXTRACTORS: Registry[FeatureExtractor] = Registry("feature extractor", package="guidenav.perception.features")
MATCHERS: Registry[FeatureMatcher] = Registry("feature matcher", package="guidenav.perception.features")


def check_image(image: np.ndarray) -> np.ndarray:
    """An RGB (H, W, 3) or grey (H, W) uint8 image, or a one-line error saying what is wrong."""
    if not isinstance(image, np.ndarray):
        raise GuideNavError(f"expected an image as a numpy array, got {type(image).__name__}")
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3)):
        raise GuideNavError(f"expected an (H, W, 3) RGB or (H, W) grey image, got shape {image.shape}")
    if image.shape[0] < 16 or image.shape[1] < 16:
        raise GuideNavError(
            f"image of {image.shape[1]}x{image.shape[0]} pixels is too small for local features"
        )
    if image.dtype != np.uint8:
        raise GuideNavError(f"expected a uint8 image, got {image.dtype}")
    return image[..., 0] if image.ndim == 3 and image.shape[2] == 1 else image


def to_gray(image: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
