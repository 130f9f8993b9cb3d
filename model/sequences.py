"""Image sequences with exact ground-truth flow (and TTC).

Every generator samples a continuous motion of a still image with cubic-spline
interpolation (the image extended by reflection where the motion reaches outside it),
so the flow at every pixel is known in closed form.  Frames are returned as uint8 (the
core's input format).  Flow is in pixels/frame, x to the right and y down, and is the
instantaneous flow, which for these motions does not change with time at a fixed pixel.

Time ``t`` is counted in frames from the window's centre frame, so an ``n``-frame
sequence spans ``t = -(n // 2) .. n - 1 - n // 2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .config import check_noise

__all__ = [
    "Sequence", "translation", "rotation", "looming", "ttc_looming",
    "sample", "to_uint8",
]


@dataclass
class Sequence:
    """Frames ``(n, H, W)`` uint8, flow ``(2, H, W)`` (vx, vy) for the motion, and, for
    TTC sequences, ``ttc`` (s) per frame and per-frame flow ``(n, 2, H, W)``."""

    frames: np.ndarray
    flow: np.ndarray
    kind: str
    params: dict
    ttc: np.ndarray | None = None


def to_uint8(x: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)


def sensor_noise(frames: np.ndarray, sigma: float = 0.0, flicker: float = 0.0,
                 seed: int = 0) -> np.ndarray:
    """``frames`` (uint8) as a camera would give them: each frame's brightness scaled by
    its own factor uniform in ``1 +- flicker`` (frame-to-frame flicker), then Gaussian
    sensor noise of ``sigma`` grey levels per pixel, rounded and clipped to 0..255.
    Deterministic for a ``seed``."""
    check_noise(sigma, flicker)
    rng = np.random.default_rng(seed)
    x = np.asarray(frames, dtype=np.float64)
    gain = 1.0 + rng.uniform(-flicker, flicker, size=(x.shape[0],) + (1,) * (x.ndim - 1))
    return to_uint8(x * gain + rng.normal(0.0, sigma, size=x.shape) if sigma
                    else x * gain)


def sample(coeffs: np.ndarray, y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Cubic-spline sample of an image whose spline coefficients are ``coeffs``."""
    return ndimage.map_coordinates(coeffs, [y, x], order=3, mode="reflect", prefilter=False)


def _coeffs(img: np.ndarray) -> np.ndarray:
    return ndimage.spline_filter(np.asarray(img, dtype=np.float64), order=3, mode="reflect")


def _times(n: int) -> np.ndarray:
    return np.arange(n) - n // 2


def _grid(shape):
    h, w = shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    return y, x, (h - 1) / 2.0, (w - 1) / 2.0


def translation(img: np.ndarray, vx: float, vy: float, n: int) -> Sequence:
    """Constant translation by (vx, vy) pixels/frame."""
    c = _coeffs(img)
    y, x, _, _ = _grid(img.shape)
    frames = np.stack([sample(c, y - vy * t, x - vx * t) for t in _times(n)])
    flow = np.stack([np.full(img.shape, vx), np.full(img.shape, vy)])
    return Sequence(to_uint8(frames), flow, "translation", {"vx": vx, "vy": vy})


def rotation(img: np.ndarray, omega: float, n: int) -> Sequence:
    """Rotation about the image centre at ``omega`` radians/frame (clockwise on screen)."""
    c = _coeffs(img)
    y, x, cy, cx = _grid(img.shape)
    frames = []
    for t in _times(n):
        a = -omega * t
        ca, sa = np.cos(a), np.sin(a)
        xs = cx + ca * (x - cx) - sa * (y - cy)
        ys = cy + sa * (x - cx) + ca * (y - cy)
        frames.append(sample(c, ys, xs))
    flow = np.stack([-omega * (y - cy), omega * (x - cx)])
    return Sequence(to_uint8(np.stack(frames)), flow, "rotation", {"omega": omega})


def looming(img: np.ndarray, rate: float, n: int) -> Sequence:
    """Expansion about the centre: each frame the preceding one scaled by ``exp(rate)``."""
    c = _coeffs(img)
    y, x, cy, cx = _grid(img.shape)
    frames = [sample(c, cy + (y - cy) * np.exp(-rate * t), cx + (x - cx) * np.exp(-rate * t))
              for t in _times(n)]
    flow = np.stack([rate * (x - cx), rate * (y - cy)])
    return Sequence(to_uint8(np.stack(frames)), flow, "looming", {"rate": rate})


def ttc_looming(
    src: np.ndarray,
    *,
    shape: tuple[int, int],
    ttc0: float,
    fps: float,
    inner: tuple[int, int] | None = None,
    n: int | None = None,
    background: float = 128.0,
) -> Sequence:
    """The TTC sequences of Section 3.2.

    The first frame is ``src`` rescaled to ``inner`` (h, w; default half of ``shape``)
    on a constant gray ``shape`` background; the camera approaches at constant speed so that frame ``k``
    has TTC ``ttc0 - k / fps`` and magnification ``ttc0 / TTC_k`` (``n`` frames, by
    default until TTC reaches one frame).  Each frame is rendered from the full-resolution
    source, low-pass filtered to the sampling rate it is seen at.
    """
    src = np.asarray(src, dtype=np.float64)
    if n is None:
        n = int(round(ttc0 * fps))
    h, w = shape
    ih, iw = (h // 2, w // 2) if inner is None else inner
    y, x, cy, cx = _grid(shape)
    sy, sx = src.shape[0] / ih, src.shape[1] / iw  # source pixels per inner pixel
    ttc = ttc0 - np.arange(n) / fps
    frames = np.empty((n, h, w))
    flows = np.empty((n, 2, h, w))
    blurred = {}
    for k in range(n):
        m = ttc0 / ttc[k]
        u, v = (x - cx) / m, (y - cy) / m  # inner-image coordinates about its centre
        inside = (np.abs(u) <= iw / 2) & (np.abs(v) <= ih / 2)
        # Source pixels per output pixel; blur to avoid aliasing when above one.
        step = max(sx, sy) / m
        sigma = round(0.5 * np.sqrt(max(step**2 - 1.0, 0.0)), 1)
        if sigma not in blurred:
            blurred[sigma] = _coeffs(ndimage.gaussian_filter(src, sigma) if sigma > 0 else src)
        val = sample(blurred[sigma], (v + ih / 2) * sy - 0.5, (u + iw / 2) * sx - 0.5)
        frames[k] = np.where(inside, val, background)
        a = 1.0 / (ttc[k] * fps)  # divergence / 2, per frame
        flows[k] = np.stack([a * (x - cx), a * (y - cy)])
    seq = Sequence(to_uint8(frames), flows, "ttc_looming",
                   {"ttc0": ttc0, "fps": fps, "inner": [ih, iw]}, ttc=ttc)
    return seq
