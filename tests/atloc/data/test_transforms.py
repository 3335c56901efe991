"""Crops, the OpenCV colour jitter against torchvision's, image statistics, normalisation."""

import numpy as np
import pytest
import torch
import torchvision.transforms.v2.functional as TF
from hypothesis import given, settings
from hypothesis import strategies as st

from atloc.data.transforms import (ColorJitter, ImageNormalizer, ImageStats, adjust_brightness, adjust_contrast,
                                   adjust_hue, adjust_saturation, crop, crop_origin)
from atloc.errors import AtLocError


@pytest.fixture(scope="module")
def photo():
    from skimage import data
    return np.ascontiguousarray(data.astronaut()[::4, ::4])  # 128x128 RGB, real colours


def tv(fn, image, factor):
    out = fn(torch.from_numpy(image).permute(2, 0, 1), factor)
    return out.permute(1, 2, 0).numpy()


def mean_abs(a, b):
    return np.abs(a.astype(np.int16) - b.astype(np.int16)).mean()


@pytest.mark.parametrize("factor", [0.3, 0.8, 1.6])
def test_brightness_contrast_saturation_match_torchvision(photo, factor):
    for ours, theirs in [(adjust_brightness, TF.adjust_brightness), (adjust_contrast, TF.adjust_contrast),
                         (adjust_saturation, TF.adjust_saturation)]:
        # rounding and torchvision's slightly different grey weights: within one level on average
        assert mean_abs(ours(photo, factor), tv(theirs, photo, factor)) < 1.0, ours.__name__


@pytest.mark.parametrize("factor", [-0.5, -0.2, 0.1, 0.37, 0.5])
def test_hue_matches_torchvision(photo, factor):
    # OpenCV's 8-bit HSV quantises hue to 1/256 turn and saturation to 1/255
    assert mean_abs(adjust_hue(photo, factor), tv(TF.adjust_hue, photo, factor)) < 2.5


def test_hue_zero_is_identity_and_half_turn_swaps_complements():
    red = np.zeros((4, 4, 3), np.uint8)
    red[..., 0] = 200
    assert mean_abs(adjust_hue(red, 0.0), red) < 1
    cyan = adjust_hue(red, 0.5)
    assert cyan[0, 0, 0] < 5 and cyan[0, 0, 1] > 190 and cyan[0, 0, 2] > 190


def test_jitter_factor_ranges_and_reproducibility(photo):
    jitter = ColorJitter()
    g = torch.Generator().manual_seed(3)
    for _ in range(200):
        order, b, c, s, h = jitter.sample(g)
        assert sorted(order) == [0, 1, 2, 3]
        assert 0.3 <= b <= 1.7 and 0.3 <= c <= 1.7 and 0.3 <= s <= 1.7 and -0.5 <= h <= 0.5
    a = jitter(photo, torch.Generator().manual_seed(7))
    b = jitter(photo, torch.Generator().manual_seed(7))
    np.testing.assert_array_equal(a, b)
    assert a.dtype == np.uint8 and a.shape == photo.shape
    assert not np.array_equal(a, jitter(photo, torch.Generator().manual_seed(8)))


def test_jitter_without_hue_keeps_hue_and_respects_its_ranges(photo):
    jitter = ColorJitter(brightness=0.4, contrast=0.4, saturation=0.3, hue=0.0)
    g = torch.Generator().manual_seed(1)
    for _ in range(200):
        _, b, c, s, h = jitter.sample(g)
        assert 0.6 <= b <= 1.4 and 0.6 <= c <= 1.4 and 0.7 <= s <= 1.3 and h == 0.0
    grey = np.full((8, 8, 3), 100, np.uint8)  # no hue to change: only brightness/contrast act on grey
    out = jitter(grey, torch.Generator().manual_seed(2))
    assert np.ptp(out.astype(int), axis=-1).max() <= 1


@pytest.mark.parametrize("kwargs", [dict(brightness=1.5), dict(contrast=-0.1), dict(saturation=2.0),
                                    dict(hue=0.6)])
def test_jitter_out_of_range_is_refused(kwargs):
    name, value = next(iter(kwargs.items()))
    with pytest.raises(AtLocError, match=rf"{name} {value} is outside"):
        ColorJitter(**kwargs)


@settings(max_examples=50, deadline=None)
@given(st.integers(40, 90), st.integers(40, 90), st.integers(8, 40), st.booleans())
def test_crop_stays_inside(h, w, size, train):
    r, c = crop_origin(h, w, size, train)
    assert 0 <= r <= h - size and 0 <= c <= w - size
    if not train:
        assert (r, c) == ((h - size) // 2, (w - size) // 2)
    assert crop(np.zeros((h, w, 3)), (r, c), size).shape == (size, size, 3)


def test_crop_larger_than_image():
    with pytest.raises(AtLocError, match="larger"):
        crop_origin(50, 60, 64, True)


def test_random_crops_cover_all_offsets():
    seen = {crop_origin(10, 12, 8, True) for _ in range(500)}
    assert seen == {(r, c) for r in range(3) for c in range(5)}


def test_image_stats_exact_and_std_not_variance():
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, size=(10, 8, 6, 3), dtype=np.uint8)
    stats = ImageStats.from_images(images, chunk=3)
    x = images.reshape(-1, 3) / 255.0
    np.testing.assert_allclose(stats.mean, x.mean(0), rtol=1e-9)
    np.testing.assert_allclose(stats.std, x.std(0), rtol=1e-9)
    assert ImageStats.from_dict(stats.to_dict()) == stats
    flat = ImageStats.from_images(np.full((2, 4, 4, 3), 7, np.uint8))
    assert flat.std == (1 / 255,) * 3  # constant channel: unscaled, not inf


def test_image_stats_save_load(tmp_path):
    s = ImageStats((0.1, 0.2, 0.3), (0.4, 0.5, 0.6))
    s.save(tmp_path / "image_stats.json")
    assert ImageStats.load(tmp_path / "image_stats.json") == s
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(AtLocError, match="bad.json"):
        ImageStats.load(tmp_path / "bad.json")


def test_normalizer_layout_and_values():
    stats = ImageStats((0.5, 0.25, 0.0), (0.5, 0.25, 1.0))
    norm = ImageNormalizer(stats)
    images = torch.zeros(2, 4, 5, 3, dtype=torch.uint8)
    images[..., 0] = 255
    out = norm(images)
    assert out.shape == (2, 3, 4, 5)
    assert out.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(out[:, 0], torch.ones(2, 4, 5))  # (1 - 0.5) / 0.5
    torch.testing.assert_close(out[:, 1], torch.full((2, 4, 5), -1.0))  # (0 - 0.25) / 0.25
    assert norm(torch.zeros(2, 3, 4, 5, 3, dtype=torch.uint8)).shape == (2, 3, 3, 4, 5)
    with pytest.raises(ValueError, match="uint8"):
        norm(torch.zeros(2, 4, 5, 3))
