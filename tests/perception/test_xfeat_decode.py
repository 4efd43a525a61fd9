"""XFeat's numpy sampling against torch's ``grid_sample``, which the package's decoding calls."""

from __future__ import annotations

import numpy as np
import pytest

from guidenav.perception.features.xfeat_decode import (
    XFeatMaps,
    axis_taps,
    decode,
    sample_bicubic,
    sample_bilinear,
    sample_nearest,
)


def _every_pixel(width: int, height: int) -> np.ndarray:
    ys, xs = np.mgrid[0:height, 0:width]
    return np.stack([xs.ravel(), ys.ravel()], axis=1)


def _grid_sample(maps: np.ndarray, points: np.ndarray, size: tuple[int, int], mode: str) -> np.ndarray:
    """(N, C) as the package samples: positions normalised by (extent - 1), align_corners=False."""
    torch = pytest.importorskip("torch")
    grid = points.astype(np.float32) / np.array([size[0] - 1, size[1] - 1], np.float32) * 2.0 - 1.0
    with torch.inference_mode():
        out = torch.nn.functional.grid_sample(
            torch.from_numpy(maps)[None],
            torch.from_numpy(grid)[None, None],
            mode=mode,
            align_corners=False,
            padding_mode="zeros",
        )
    return out[0, :, 0].numpy().T


@pytest.mark.parametrize("size", [(320, 224), (288, 192), (64, 32)])
def test_sampling_at_every_pixel_equals_grid_sample(size):
    rng = np.random.default_rng(size[0])
    maps = rng.standard_normal((5, size[1] // 8, size[0] // 8)).astype(np.float32)
    points = _every_pixel(*size)
    cubic, linear = sample_bicubic(maps, points, size), sample_bilinear(maps, points, size)
    # torch forms its weights from the source position in another order (x1 - x against
    # 1 - (x - x0)): float32 rounding at positions of up to 40 map pixels, ~1e-5 on unit values;
    # a wrong tap or weight would be off by ~0.1
    np.testing.assert_allclose(cubic, _grid_sample(maps, points, size, "bicubic"), atol=3e-5)
    np.testing.assert_allclose(linear, _grid_sample(maps, points, size, "bilinear"), atol=3e-5)
    heatmap = rng.random((size[1], size[0])).astype(np.float32)
    nearest = _grid_sample(heatmap[None], points, size, "nearest")[:, 0]
    np.testing.assert_array_equal(sample_nearest(heatmap, points, size), nearest)


def test_the_tables_are_shared_and_cannot_be_changed():
    index, weight = axis_taps(320, 40, "cubic")
    assert axis_taps(320, 40, "cubic")[0] is index and index.shape == weight.shape == (320, 4)
    with pytest.raises(ValueError):
        weight[0, 0] = 1.0


def test_decode_keeps_the_best_local_maxima_with_unit_descriptors():
    rng = np.random.default_rng(5)
    h, w = 12, 16
    maps = XFeatMaps(
        rng.standard_normal((64, h, w)).astype(np.float32),
        rng.standard_normal((65, h, w)).astype(np.float32) * 3.0,
        rng.random((1, h, w)).astype(np.float32),
        (8 * w, 8 * h),
    )
    everything = decode(maps, 10_000, 0.0)
    best = decode(maps, 50, 0.0)
    assert len(best.keypoints) == 50 and len(everything.keypoints) > 50
    np.testing.assert_array_equal(best.keypoints, everything.keypoints[:50])
    assert np.all(np.diff(everything.scores) <= 0) and np.all(everything.scores > 0)
    np.testing.assert_allclose(np.linalg.norm(everything.descriptors, axis=1), 1.0, atol=1e-5)
    assert decode(maps, 50, 1.0).keypoints.shape == (0, 2)
