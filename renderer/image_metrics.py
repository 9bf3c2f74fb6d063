"""Image similarity: PSNR and SSIM (Wang, Bovik, Sheikh and Simoncelli 2004) on 8-bit images.

Pure numpy on arrays; bench/conformance.py scores our renders against the Khronos reference
screenshots with them (docs/gltf.md "Conformance").
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

SSIM_WINDOW = 11
"""Side of SSIM's Gaussian window in pixels (Wang et al.: 11 × 11, σ = 1.5)."""
SSIM_SIGMA = 1.5
SSIM_K1, SSIM_K2 = 0.01, 0.03

REC601_LUMA = np.array([0.299, 0.587, 0.114])
"""Weights of Y' from R'G'B' (ITU-R BT.601, MATLAB's rgb2gray, the SSIM paper's grey)."""


def psnr(a: np.ndarray, b: np.ndarray, peak: float = 255.0) -> float:
    """Peak signal-to-noise ratio in dB, 10·log10(peak² / MSE) over every value of ``a`` and
    ``b`` (same shape, e.g. (H, W, 3) uint8); ``inf`` for identical images."""
    if a.shape != b.shape:
        raise ValueError(f"shapes differ: {a.shape} vs {b.shape}")
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0.0 else float(10.0 * np.log10(peak * peak / mse))


def luma(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) R'G'B' (8-bit codes, sRGB-encoded) → (H, W) float64 Y' in the same units."""
    return rgb[..., :3].astype(np.float64) @ REC601_LUMA


def gaussian_window(size: int = SSIM_WINDOW, sigma: float = SSIM_SIGMA) -> np.ndarray:
    """(size,) 1-D Gaussian weights summing to 1; the 2-D window is its outer product."""
    x = np.arange(size, dtype=np.float64) - (size - 1) / 2.0
    w = np.exp(-(x * x) / (2.0 * sigma * sigma))
    return w / w.sum()


def _filter_valid(image: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(H, W) → (H - n + 1, W - n + 1): ``image`` weighted by the separable window w ⊗ w at
    every position where the window lies wholly inside (MATLAB's filter2 'valid')."""
    rows = sliding_window_view(image, w.size, axis=0) @ w
    return sliding_window_view(rows, w.size, axis=1) @ w


def ssim_map(x: np.ndarray, y: np.ndarray, peak: float = 255.0) -> np.ndarray:
    """The local SSIM index of two (H, W) grey images (H, W ≥ 11) at every 11 × 11 window
    position, (H - 10, W - 10): ((2 μx μy + C1)(2 σxy + C2)) / ((μx² + μy² + C1)(σx² + σy² + C2))
    with Gaussian-weighted (σ = 1.5) means, variances and covariance, C1 = (0.01 · peak)²,
    C2 = (0.03 · peak)²."""
    if x.shape != y.shape or x.ndim != 2:
        raise ValueError(f"two grey images of one shape are needed: {x.shape} vs {y.shape}")
    if min(x.shape) < SSIM_WINDOW:
        raise ValueError(f"SSIM needs at least {SSIM_WINDOW} × {SSIM_WINDOW} pixels: {x.shape}")
    x, y = x.astype(np.float64), y.astype(np.float64)
    w = gaussian_window()
    c1, c2 = (SSIM_K1 * peak) ** 2, (SSIM_K2 * peak) ** 2
    mu_x, mu_y = _filter_valid(x, w), _filter_valid(y, w)
    var_x = _filter_valid(x * x, w) - mu_x * mu_x
    var_y = _filter_valid(y * y, w) - mu_y * mu_y
    cov = _filter_valid(x * y, w) - mu_x * mu_y
    return ((2.0 * mu_x * mu_y + c1) * (2.0 * cov + c2)) / (
        (mu_x * mu_x + mu_y * mu_y + c1) * (var_x + var_y + c2)
    )


def ssim(a: np.ndarray, b: np.ndarray, peak: float = 255.0) -> float:
    """Mean SSIM of two images: (H, W) grey, or (H, W, 3|4) 8-bit R'G'B'(A) compared on their
    BT.601 luma (alpha ignored). 1 for identical images."""
    if a.ndim == 3:
        a, b = luma(a), luma(b)
    return float(np.mean(ssim_map(a, b, peak)))
