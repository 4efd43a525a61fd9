"""The review's findings in a trainer's words: a darkened frame is too dark, not blurred; a
blurred one is blurred; a repeated one is almost the same as the one before (issue 32, 7)."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
from review_maps import street_panorama

from guidenav.review.findings import SAME_AS_BEFORE, review_route

BLURRED, DARK, BRIGHT, REPEATED = 6, 12, 16, 20


def _route() -> SimpleNamespace:
    """24 views along a street: one blurred by a jolt, one darkened, one brightened, one repeated."""
    pano = street_panorama()
    images = [pano[:, 18 * i : 18 * i + 160].copy() for i in range(24)]
    images[BLURRED] = cv2.filter2D(images[BLURRED], -1, np.full((1, 9), 1 / 9, np.float32))
    images[DARK] = (images[DARK] * 0.35).astype(np.uint8)
    images[BRIGHT] = (255 - (255 - images[BRIGHT].astype(np.float32)) * 0.3).astype(np.uint8)
    images[REPEATED] = images[REPEATED - 1].copy()
    keyframes = [SimpleNamespace(index=i, image=image, quality=0.9) for i, image in enumerate(images)]
    return SimpleNamespace(keyframes=keyframes)


def test_each_finding_is_named_as_a_trainer_would_name_it():
    found = review_route(_route()).keyframes
    assert found[BLURRED].flags == ("blurred",)
    assert found[DARK].flags == ("too dark",) and "too dark" in found[DARK].words
    assert found[BRIGHT].flags == ("too bright",)
    assert found[REPEATED].flags == (SAME_AS_BEFORE,)
    flagged = {k.index for k in found if k.flagged}
    assert flagged == {BLURRED, DARK, BRIGHT, REPEATED}
    assert found[3].words == ("sharp", "well exposed")
    assert found[0].words == ("sharp", "well exposed")  # the first has no change to judge
    assert (
        "grey level" in found[DARK].reasons[0] and found[DARK].sharpness_ratio < 0.6
    )  # softer, yet not "blurred"
