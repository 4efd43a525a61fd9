"""Local features and matching: XFeat (bundled weights) with mutual NN, LighterGlue, and ORB.

Each backend is one module of this package, named as the backend, whose class registers itself
in ``EXTRACTORS`` or ``MATCHERS`` (see ``guidenav.registry``); only the asked-for module is
imported, and torch only when a torch backend is created, so ORB works without torch.
"""

from __future__ import annotations

from typing import Any

from guidenav.perception.features.base import (
    EXTRACTORS,
    MATCHERS,
    FeatureExtractor,
    FeatureMatcher,
    LocalFeatures,
    Matches,
)
from guidenav.perception.features.cache import KeyframeFeatureCache

DEFAULT_EXTRACTOR = "xfeat"
DEFAULT_MATCHER = "mnn"


def create_extractor(
    name: str = DEFAULT_EXTRACTOR, overrides: dict[str, Any] | None = None
) -> FeatureExtractor:
    return EXTRACTORS.create(name, overrides)


def create_matcher(name: str = DEFAULT_MATCHER, overrides: dict[str, Any] | None = None) -> FeatureMatcher:
    return MATCHERS.create(name, overrides)


__all__ = [
    "DEFAULT_EXTRACTOR",
    "DEFAULT_MATCHER",
    "EXTRACTORS",
    "MATCHERS",
    "FeatureExtractor",
    "FeatureMatcher",
    "KeyframeFeatureCache",
    "LocalFeatures",
    "Matches",
    "create_extractor",
    "create_matcher",
]
