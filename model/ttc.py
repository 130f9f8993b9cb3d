"""Divergence (Eq. 4), validity, NS x NS smoothing and TTC (Eq. 5): float reference.

Also the TTC table's :class:`Calibration` (the measured-to-true divergence map that
Eq. (5) is applied through); its fit, ``tauflow calibrate``, is
:mod:`tauflow.model.calibrate`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import Config

__all__ = ["Calibration", "IDENTITY", "divergence", "box_sum", "smooth", "ttc_seconds",
           "heat_value", "global_ttc", "mean_div_ttc"]

D0 = 0.02


@dataclass(frozen=True)
class Calibration:
    """``true divergence = a * d0 * (d / d0) ** c`` for ``d > 0``; identity otherwise."""

    a: float = 1.0
    c: float = 1.0
    d0: float = D0

    def true_div(self, d):
        d = np.asarray(d, dtype=np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            g = self.a * self.d0 * np.power(np.maximum(d, 1e-300) / self.d0, self.c)
        return np.where(d > 0, g, d)

    def measured_div(self, t):
        """Inverse of :meth:`true_div` for positive true divergences."""
        t = np.asarray(t, dtype=np.float64)
        return self.d0 * np.power(t / (self.a * self.d0), 1.0 / self.c)

    def as_dict(self) -> dict:
        return {"a": self.a, "c": self.c, "d0": self.d0}

    @classmethod
    def from_dict(cls, d: dict | None) -> "Calibration | None":
        return None if d is None else cls(float(d["a"]), float(d["c"]), float(d.get("d0", D0)))


IDENTITY = Calibration()


def divergence(vx, vy, valid_x, valid_y, spacing: int = 1):
    """Central-difference divergence and its validity.

    ``div(y, x) = (vx(y, x+1) - vx(y, x-1)) / 2 + (vy(y+1, x) - vy(y-1, x)) / 2``, valid
    only where all four flow components are valid; the one-point frame edge is invalid.
    On a probe grid the neighbours are ``spacing`` pixels apart, so the sum is divided
    by ``2 * spacing``.
    """
    div = np.zeros(vx.shape)
    ok = np.zeros(vx.shape, dtype=bool)
    div[1:-1, 1:-1] = (((vx[1:-1, 2:] - vx[1:-1, :-2]) + (vy[2:, 1:-1] - vy[:-2, 1:-1]))
                       / (2 * spacing))
    ok[1:-1, 1:-1] = (valid_x[1:-1, 2:] & valid_x[1:-1, :-2]
                      & valid_y[2:, 1:-1] & valid_y[:-2, 1:-1])
    div[~ok] = 0.0
    return div, ok


def box_sum(a: np.ndarray, n: int) -> np.ndarray:
    """Sum over the ``n x n`` window centred on each pixel, zero outside the frame."""
    r = n // 2
    p = np.pad(a, ((r + 1, r), (r + 1, r)))
    c = p.cumsum(0).cumsum(1)
    return c[n:, n:] - c[:-n, n:] - c[n:, :-n] + c[:-n, :-n]


def smooth(div: np.ndarray, ok: np.ndarray, cfg: Config):
    """Mean of the valid divergence over the NS x NS neighbourhood.

    Invalid when more than ``invalid_fraction`` of the neighbourhood (pixels outside the
    frame included) is invalid.
    """
    n = cfg.smooth
    s = box_sum(np.where(ok, div, 0.0), n)
    count = box_sum(ok.astype(np.int64), n)
    valid = (n * n - count) <= cfg.max_invalid
    mean = np.where(valid, s / np.maximum(count, 1), 0.0)
    return mean, valid


def ttc_seconds(div_s: np.ndarray, valid: np.ndarray, cfg: Config, cal=None) -> np.ndarray:
    """Eq. (5) in seconds: ``(2 / div - latency) / fps``.

    NaN where invalid, +inf where the divergence is not positive (nothing approaches);
    not below 0 (a collision the latency term places in the past is imminent).  ``cal``
    (:class:`Calibration`) first maps the measured divergence to the true one it stands
    for.
    """
    d = div_s if cal is None else cal.true_div(div_s)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (2.0 / d - cfg.latency) / cfg.fps
    t = np.where(div_s > 0, np.maximum(t, 0.0), np.inf)
    return np.where(valid, t, np.nan)


def heat_value(ttc: np.ndarray, cfg: Config) -> np.ndarray:
    """The value a TTC map shows: clamped to [ttc_min, ttc_max], NaN stays invalid."""
    return np.clip(ttc, cfg.ttc_min, cfg.ttc_max)


def global_ttc(ttc: np.ndarray, cfg: Config) -> float:
    """Global average of the valid (clamped) TTC of one frame, as the paper's Figure 4.

    NaN when no pixel is valid.
    """
    v = heat_value(ttc, cfg)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else float("nan")


def mean_div_ttc(div_s: np.ndarray, valid: np.ndarray, cfg: Config, cal=None) -> float:
    """A frame's TTC from its mean valid smoothed divergence, unclamped (s).

    A second global estimator beside :func:`global_ttc`: free of the bias that averaging
    ``1 / div`` over noisy pixels, and clamping, give.  NaN when nothing is valid or
    the mean divergence is not positive.
    """
    d = div_s[valid]
    if not d.size or d.mean() <= 0:
        return float("nan")
    m = d.mean() if cal is None else float(cal.true_div(d.mean()))
    return float((2.0 / m - cfg.latency) / cfg.fps)
