"""Learned global descriptors: xfeat (bundled weights) and the dinov3/cosplace adapters.

dinov3 and cosplace are exercised with tiny randomly initialised stand-ins (their plumbing,
never their accuracy): a stand-in module passed as ``network``, a checkpoint written by the
test and loaded back through the real loading path, and a fake local torch.hub directory.
"""

from __future__ import annotations

import textwrap

import cv2
import numpy as np
import pytest
import torch
from torch import nn

from guidenav.errors import GuideNavError, ModelWeightsError
from guidenav.perception.descriptors import DESCRIPTORS, create_descriptor
from guidenav.perception.descriptors.cosplace import CosPlaceConfig, CosPlaceDescriptor, CosPlaceNet
from guidenav.perception.descriptors.dinov3 import DinoV3Config, DinoV3Descriptor
from guidenav.perception.descriptors.thumbnail import ThumbnailConfig, ThumbnailDescriptor


def images(n: int, h: int = 90, w: int = 120, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 255, (n, h // 6, w // 6, 3), dtype=np.uint8)
    return [np.kron(im, np.ones((6, 6, 1), np.uint8)) for im in base]


def check_rows(x: np.ndarray, n: int, dim: int) -> None:
    assert x.shape == (n, dim) and x.dtype == np.float32
    assert np.all(np.isfinite(x))
    np.testing.assert_allclose(np.linalg.norm(x, axis=1), 1.0, atol=1e-5)


@pytest.fixture(scope="module")
def xfeat():
    return create_descriptor("xfeat", {"width": 128, "height": 64})


def test_backends_are_registered():
    assert {"xfeat", "dinov3", "cosplace"} <= set(DESCRIPTORS.names())


def test_xfeat_rows_are_unit_float32_deterministic_and_batch_independent(xfeat):
    ims = images(5)
    a = xfeat.describe(ims)
    check_rows(a, 5, xfeat.dim)
    np.testing.assert_array_equal(a, xfeat.describe(ims))
    single = np.concatenate([xfeat.describe([im]) for im in ims])
    np.testing.assert_allclose(a, single, atol=1e-5)
    assert xfeat.describe([]).shape == (0, xfeat.dim)


def test_xfeat_takes_any_size_gray_and_black_images(xfeat):
    ims = [
        images(1, 33, 47)[0],
        images(1, 480, 640)[0],
        images(1)[0][..., 0],
        np.zeros((60, 80, 3), np.uint8),
    ]
    check_rows(xfeat.describe(ims), 4, xfeat.dim)


def test_xfeat_tells_places_apart(xfeat):
    ims = images(4, seed=5)
    shifted = [np.roll(im, 3, axis=1) for im in ims]  # a small viewpoint change of the same place
    sims = xfeat.describe(shifted) @ xfeat.describe(ims).T
    assert np.all(np.argmax(sims, axis=1) == np.arange(4))


def test_xfeat_vlad_pooling_and_bad_settings():
    vlad = create_descriptor("xfeat", {"width": 64, "height": 64, "pooling": "vlad", "vlad_clusters": 4})
    check_rows(vlad.describe(images(2)), 2, 4 * 64)
    with pytest.raises(GuideNavError, match="pooling"):
        create_descriptor("xfeat", {"pooling": "netvlad"})
    with pytest.raises(GuideNavError, match="multiples of 32"):
        create_descriptor("xfeat", {"width": 100})


class TinyViT(nn.Module):
    """Stand-in with a DINO-like interface: image batch in, one embedding per image out."""

    def __init__(self, dim: int = 24) -> None:
        super().__init__()
        self.patch = nn.Conv2d(3, dim, 16, 16)
        self.norm = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(self.patch(x).flatten(2).mean(2))


def test_dinov3_plumbing_with_a_random_stand_in():
    torch.manual_seed(0)
    desc = DinoV3Descriptor(DinoV3Config(width=64, height=48, batch_size=2), network=TinyViT())
    ims = images(5)
    out = desc.describe(ims)
    check_rows(out, 5, 24)
    np.testing.assert_allclose(out, np.concatenate([desc.describe([im]) for im in ims]), atol=1e-5)


def test_dinov3_loads_a_local_hub_directory_and_weights_only_checkpoint(tmp_path):
    hub = tmp_path / "dinov3"
    hub.mkdir()
    (hub / "hubconf.py").write_text(
        textwrap.dedent("""
        from torch import nn

        def dinov3_vits16(pretrained=True, **kwargs):
            assert not pretrained, "the adapter must never ask the hub code to fetch weights"
            return nn.Sequential(nn.Conv2d(3, 8, 16, 16), nn.AdaptiveAvgPool2d(1), nn.Flatten())
    """)
    )
    torch.manual_seed(1)
    reference = nn.Sequential(nn.Conv2d(3, 8, 16, 16), nn.AdaptiveAvgPool2d(1), nn.Flatten())
    weights = tmp_path / "stand_in.pth"
    torch.save(reference.state_dict(), weights)
    desc = create_descriptor(
        "dinov3", {"hub_dir": str(hub), "weights": str(weights), "width": 32, "height": 32}
    )
    ims = images(3)
    expected = DinoV3Descriptor(DinoV3Config(width=32, height=32), network=reference).describe(ims)
    np.testing.assert_allclose(desc.describe(ims), expected, atol=1e-6)


def test_dinov3_without_model_files_names_what_to_supply(tmp_path):
    with pytest.raises(ModelWeightsError) as err:
        create_descriptor("dinov3")
    message = str(err.value)
    assert "--hub-dir" in message and "--weights" in message and "\n" not in message
    with pytest.raises(ModelWeightsError, match="hubconf.py"):
        create_descriptor("dinov3", {"hub_dir": str(tmp_path), "weights": str(tmp_path / "w.pth")})


def test_cosplace_plumbing_with_a_random_stand_in_is_512_d():
    torch.manual_seed(0)
    desc = CosPlaceDescriptor(
        CosPlaceConfig(width=64, height=64, batch_size=2), network=CosPlaceNet("resnet18")
    )
    ims = images(3)
    out = desc.describe(ims)
    check_rows(out, 3, 512)
    np.testing.assert_allclose(out, np.concatenate([desc.describe([im]) for im in ims]), atol=1e-5)


def test_cosplace_loads_its_checkpoint_weights_only(tmp_path):
    torch.manual_seed(2)
    net = CosPlaceNet("resnet18", 512).eval()
    weights = tmp_path / "resnet18_512.pth"
    torch.save(net.state_dict(), weights)
    desc = create_descriptor("cosplace", {"weights": str(weights), "width": 64, "height": 64})
    ims = images(2)
    expected = CosPlaceDescriptor(CosPlaceConfig(width=64, height=64), network=net).describe(ims)
    np.testing.assert_allclose(desc.describe(ims), expected, atol=1e-6)
    with pytest.raises(ModelWeightsError, match="does not fit"):
        create_descriptor("cosplace", {"weights": str(weights), "backbone": "resnet34"})


class _Pickled:
    """Any object beyond tensors needs pickle to load, which weights_only refuses."""


def test_cosplace_missing_garbage_or_pickled_checkpoints_are_one_line_errors(tmp_path):
    with pytest.raises(ModelWeightsError) as err:
        create_descriptor("cosplace")
    assert "--weights" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ModelWeightsError, match="not found"):
        create_descriptor("cosplace", {"weights": str(tmp_path / "absent.pth")})
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(ModelWeightsError, match="weights-only"):
        create_descriptor("cosplace", {"weights": str(garbage)})
    pickled = tmp_path / "pickled.pth"
    torch.save({"state_dict": _Pickled()}, pickled)
    with pytest.raises(ModelWeightsError, match="weights-only"):
        create_descriptor("cosplace", {"weights": str(pickled)})


def _patch_loop(image: np.ndarray, config: ThumbnailConfig) -> np.ndarray:
    """The thumbnail normalised patch by patch (the reference for the whole-array version)."""
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    small = cv2.resize(gray, (config.width, config.height), interpolation=cv2.INTER_AREA).astype(np.float32)
    out = np.empty_like(small)
    p = config.patch
    for y in range(0, small.shape[0], p):
        for x in range(0, small.shape[1], p):
            block = small[y : y + p, x : x + p]
            out[y : y + p, x : x + p] = (block - block.mean()) / (block.std() + 1e-3)
    v = out.ravel()
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("size", [(32, 16, 8), (30, 20, 8), (16, 16, 4)])
def test_thumbnail_patches_normalised_at_once_equal_the_patch_loop(size):
    width, height, patch = size
    config = ThumbnailConfig(width=width, height=height, patch=patch)
    rng = np.random.default_rng(width)
    image = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
    got = ThumbnailDescriptor(config).describe([image])[0]
    np.testing.assert_allclose(got, _patch_loop(image, config), atol=1e-6)
