"""PSNR and SSIM (renderer/image_metrics.py) against values worked out by hand: the formulas
evaluated directly (explicit sums over one window), not through the module's filters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from renderer.image_metrics import luma, psnr, ssim, ssim_map

C1, C2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2


def test_identical_images_have_infinite_psnr_and_ssim_one() -> None:
    image = np.random.default_rng(1).integers(0, 256, (24, 30, 3), dtype=np.uint8)
    assert psnr(image, image) == math.inf
    assert ssim(image, image) == pytest.approx(1.0, abs=1e-12)


def test_a_constant_offset_gives_the_psnr_of_its_square() -> None:
    a = np.random.default_rng(2).integers(0, 200, (20, 20, 3), dtype=np.uint8)
    b = a + np.uint8(10)  # every value 10 codes higher: MSE = 100
    assert psnr(a, b) == pytest.approx(10 * math.log10(255**2 / 100))  # 28.1308 dB
    assert psnr(a, b) == pytest.approx(28.1308, abs=1e-4)
    # one channel of one pixel off by 255 in a 10 × 10 RGB image: MSE = 255² / 300
    c = np.zeros((10, 10, 3), np.uint8)
    d = c.copy()
    d[3, 4, 1] = 255
    assert psnr(c, d) == pytest.approx(10 * math.log10(300))


def test_ssim_of_two_flat_images_is_the_luminance_term() -> None:
    # σx = σy = σxy = 0, so SSIM = (2·μx·μy + C1) / (μx² + μy² + C1) everywhere
    x = np.full((16, 16), 100.0)
    y = np.full((16, 16), 120.0)
    expected = (2 * 100 * 120 + C1) / (100**2 + 120**2 + C1)  # 0.983611
    assert ssim(x, y) == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(0.983611, abs=1e-6)


def _ssim_by_hand(x: np.ndarray, y: np.ndarray) -> float:
    """SSIM of one 11 × 11 window: Wang et al.'s weighted means, variances and covariance as
    explicit double sums."""
    w = np.empty((11, 11))
    for i in range(11):
        for j in range(11):
            w[i, j] = math.exp(-((i - 5) ** 2 + (j - 5) ** 2) / (2 * 1.5**2))
    w /= w.sum()
    mx = sum(w[i, j] * x[i, j] for i in range(11) for j in range(11))
    my = sum(w[i, j] * y[i, j] for i in range(11) for j in range(11))
    vx = sum(w[i, j] * (x[i, j] - mx) ** 2 for i in range(11) for j in range(11))
    vy = sum(w[i, j] * (y[i, j] - my) ** 2 for i in range(11) for j in range(11))
    cxy = sum(w[i, j] * (x[i, j] - mx) * (y[i, j] - my) for i in range(11) for j in range(11))
    return ((2 * mx * my + C1) * (2 * cxy + C2)) / ((mx**2 + my**2 + C1) * (vx + vy + C2))


def test_ssim_map_matches_the_formula_window_by_window() -> None:
    rng = np.random.default_rng(3)
    x = rng.integers(0, 256, (13, 12)).astype(np.float64)
    y = np.clip(x + rng.normal(0, 40, x.shape), 0, 255)
    got = ssim_map(x, y)
    assert got.shape == (3, 2)  # 'valid' positions of an 11 × 11 window
    for r in range(3):
        for c in range(2):
            assert got[r, c] == pytest.approx(
                _ssim_by_hand(x[r : r + 11, c : c + 11], y[r : r + 11, c : c + 11]), rel=1e-9
            )
    assert ssim(x, y) == pytest.approx(np.mean(got))
    # an inverted image is anti-correlated: the structure term makes SSIM negative
    assert _ssim_by_hand(x[:11, :11], 255 - x[:11, :11]) < 0
    assert ssim(x[:11, :11], 255 - x[:11, :11]) == pytest.approx(
        _ssim_by_hand(x[:11, :11], 255 - x[:11, :11]), rel=1e-9
    )


def test_colour_images_are_compared_on_bt601_luma() -> None:
    red = np.zeros((12, 12, 3), np.uint8)
    red[..., 0] = 255
    assert luma(red)[0, 0] == pytest.approx(0.299 * 255)
    green = np.zeros((12, 12, 3), np.uint8)
    green[..., 1] = 255
    y_red, y_green = 0.299 * 255, 0.587 * 255
    assert ssim(red, green) == pytest.approx(
        (2 * y_red * y_green + C1) / (y_red**2 + y_green**2 + C1)
    )


def test_mismatched_or_tiny_images_are_refused() -> None:
    with pytest.raises(ValueError, match="shapes differ"):
        psnr(np.zeros((4, 4)), np.zeros((4, 5)))
    with pytest.raises(ValueError, match="one shape"):
        ssim(np.zeros((12, 12)), np.zeros((12, 13)))
    with pytest.raises(ValueError, match="at least 11"):
        ssim(np.zeros((10, 40)), np.zeros((10, 40)))
