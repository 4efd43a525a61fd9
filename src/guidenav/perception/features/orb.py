"""ORB (OpenCV): the fallback extractor that needs no torch and no weights."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from guidenav.config import check_ranges, setting
from guidenav.errors import GuideNavError
from guidenav.perception.features.base import EXTRACTORS, LocalFeatures, check_image, to_gray


@dataclass(frozen=True)
class OrbConfig:
    max_keypoints: int = setting(2048, ge=1, le=1_000_000)
    scale_factor: float = setting(1.2, gt=1, le=2)
    levels: int = setting(8, ge=1, le=32)
    # lower than OpenCV's 20 so low-contrast (winter, dusk) frames still get points
    fast_threshold: int = setting(10, ge=0, le=255)

    def __post_init__(self) -> None:
        check_ranges(self, "feature extractor orb")
        # OpenCV fails on a pyramid level that rounds to 0 pixels: keep the coarsest level of the
        # smallest image the extractors take (16 px, features.base.check_image) at least 1 px.
        if self.scale_factor ** (self.levels - 1) > 32:
            raise GuideNavError(
                f"feature extractor orb: scale_factor ** (levels - 1) must be <= 32, got "
                f"{self.scale_factor} ** {self.levels - 1}"
            )


@EXTRACTORS.register(OrbConfig, "ORB (OpenCV), binary descriptors, no torch needed")
class OrbExtractor:

    def __init__(self, config: OrbConfig) -> None:
        self.config = config
        self._orb = cv2.ORB_create(
            nfeatures=config.max_keypoints,
            scaleFactor=config.scale_factor,
            nlevels=config.levels,
            fastThreshold=config.fast_threshold,
        )

    def extract(self, image: np.ndarray) -> LocalFeatures:
        gray = to_gray(check_image(image))
        size = (int(gray.shape[1]), int(gray.shape[0]))
        keypoints, descriptors = self._orb.detectAndCompute(gray, None)
        if descriptors is None or not keypoints:
            return LocalFeatures.empty(size, dim=32, dtype=np.uint8)
        xy = np.array([k.pt for k in keypoints], np.float32)
        scores = np.array([k.response for k in keypoints], np.float32)
        return LocalFeatures(xy, descriptors.astype(np.uint8), scores, size)
