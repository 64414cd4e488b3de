"""City GPS features: FAST points, descriptors, row-wise stereo disparity, matching."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.trackers.features import (
    PATCH_SIDE,
    describe,
    descriptor_distance,
    detect,
    match_guided,
    stereo_disparity,
    stereo_features,
)


def _texture(rng: np.random.Generator, h: int = 192, w: int = 640) -> np.ndarray:
    """A blob texture: smoothed noise with contrast, as a grey uint8 image."""
    a = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 2.0)
    a = (a - a.mean()) / a.std() * 50.0 + 128.0
    return np.clip(a, 0, 255).astype(np.uint8)


def _shift(img: np.ndarray, dx: float) -> np.ndarray:
    """``img`` moved ``dx`` pixels to the left (sub-pixel, bilinear)."""
    M = np.float32([[1, 0, -dx], [0, 1, 0]])
    return cv2.warpAffine(img, M, img.shape[::-1], flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REFLECT)  # fmt: skip


def test_detect_spreads_points_and_keeps_the_border():
    img = _texture(np.random.default_rng(0))
    uv = detect(img, 150)
    assert 100 <= len(uv) <= 150
    h, w = img.shape
    assert (uv[:, 0] >= PATCH_SIDE).all() and (uv[:, 0] < w - PATCH_SIDE).all()
    assert (uv[:, 1] >= PATCH_SIDE).all() and (uv[:, 1] < h - PATCH_SIDE).all()
    cells = {(int(u // 16), int(v // 16)) for u, v in uv}
    assert len(cells) == len(uv)  # one point per grid cell at most
    assert len(detect(np.full((192, 640), 90, np.uint8), 100)) == 0  # a blank wall


@pytest.mark.parametrize("disparity", [7.3, 21.6])
def test_stereo_disparity_recovers_a_known_shift_to_a_fraction_of_a_pixel(disparity):
    left = _texture(np.random.default_rng(1))
    right = _shift(left, disparity)
    uv = detect(left, 200)
    uv = uv[uv[:, 0] > disparity + 2 * PATCH_SIDE]
    d = stereo_disparity(left, right, uv, max_disparity=64.0)
    ok = np.isfinite(d)
    assert ok.mean() > 0.8
    assert np.median(np.abs(d[ok] - disparity)) < 0.1
    assert np.abs(d[ok] - disparity).max() < 0.5


def test_stereo_disparity_refuses_points_without_a_partner():
    left = _texture(np.random.default_rng(2))
    right = _texture(np.random.default_rng(3))  # another scene: nothing matches
    uv = detect(left, 200)
    d = stereo_disparity(left, right, uv, max_disparity=64.0)
    assert np.isnan(d).mean() > 0.9


def test_patch_descriptors_are_unit_and_orb_are_bit_strings():
    img = _texture(np.random.default_rng(4))
    uv = detect(img, 100)
    uv_p, p = describe(img, uv, "patch")
    assert p.shape == (len(uv), 256) and np.allclose(np.linalg.norm(p, axis=1), 1.0, atol=1e-5)
    uv_o, o = describe(img, uv, "orb")
    assert o.dtype == np.uint8 and o.shape[1] == 32 and len(uv_o) == len(o) > 0.8 * len(uv)
    assert np.allclose(np.diag(descriptor_distance(p, p, "patch")), 0.0, atol=1e-5)
    assert (np.diag(descriptor_distance(o, o, "orb")) == 0).all()
    with pytest.raises(InvalidValueError, match="unknown descriptor 'sift'"):
        describe(img, uv, "sift")


@pytest.mark.parametrize("kind", ["patch", "orb"])
def test_guided_matching_pairs_the_same_points_across_a_motion(kind):
    rng = np.random.default_rng(5)
    a = _texture(rng)
    b = _shift(a, 4.0)  # the scene moved 4 px left
    fa = stereo_features(a, _shift(a, 10.0), max_points=300, max_disparity=40.0, kind=kind)
    fb = stereo_features(b, _shift(b, 10.0), max_points=300, max_disparity=40.0, kind=kind)
    predicted = fa.uv - [4.0, 0.0]
    q, t = match_guided(predicted, fa.descriptors, fb.uv, fb.descriptors, kind, 6.0)
    assert len(q) > 0.5 * len(fa)
    assert np.abs(fb.uv[t] - predicted[q]).max() <= 1.0  # the same points, not neighbours
    assert len(set(t.tolist())) == len(t)
    # the radius is a hard limit: predicted 40 px off, nothing within 6 px matches
    q2, _ = match_guided(predicted + [40.0, 0.0], fa.descriptors, fb.uv, fb.descriptors, kind, 6.0)
    assert len(q2) < 0.05 * len(fa)
