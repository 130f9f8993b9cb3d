"""Float reference of the motion-energy stage: Eq. (1)-(3).

Convolutions follow ``y[n] = sum_k h[k] x[n - k]`` with zero padding, tap ``k = 0`` at
index ``len(h) // 2``.  Each 1-D filter is applied as a banded matrix, which lets the
same code produce whole frames or only chosen rows and columns (the evaluation samples
every 10th pixel; training samples 10 locations).

Only the non-negative temporal frequencies are filtered: for real input,
``I_T(-fT) = conj(I_T(fT))``, so ``ME(fS, -fT) = |I_T(fT) * Gauss * conj(Gabor(fS))|^2``.
"""

from __future__ import annotations

import numpy as np

from .config import Config

__all__ = ["conv_matrix", "dog", "temporal", "spatial_energy", "channel_features", "forest_inputs",
           "to_float"]


def conv_matrix(taps: np.ndarray, n: int, rows: np.ndarray | None = None) -> np.ndarray:
    """Matrix ``M`` with ``(M @ x)[r] = sum_k taps[k] x[rows[r] - k]`` over a zero-padded ``x``."""
    r = len(taps) // 2
    out = np.arange(n) if rows is None else np.asarray(rows)
    d = out[:, None] - np.arange(n)[None, :] + r
    inside = (d >= 0) & (d < len(taps))
    m = np.zeros((len(out), n), dtype=taps.dtype)
    m[inside] = taps[d[inside]]
    return m


def to_float(frames: np.ndarray) -> np.ndarray:
    """8-bit gray to [0, 1], the intensity scale the energy threshold assumes."""
    return np.asarray(frames, dtype=np.float64) / 255.0


def _separable(x: np.ndarray, my: np.ndarray, mx: np.ndarray) -> np.ndarray:
    """``my @ x @ mx.T`` over the last two axes of ``x``, as two large matrix products."""
    lead = x.shape[:-2]
    h, w = x.shape[-2:]
    t = x.reshape(-1, w) @ mx.T                                   # (B*h, w')
    t = t.reshape(-1, h, mx.shape[0]).transpose(1, 0, 2).reshape(h, -1)
    t = (my @ t).reshape(my.shape[0], -1, mx.shape[0]).transpose(1, 0, 2)
    return t.reshape(*lead, my.shape[0], mx.shape[0])


def dog(frames: np.ndarray, cfg: Config, rows=None, cols=None) -> np.ndarray:
    """Difference of Gaussians of each frame (``(..., H, W)``, float in [0, 1]).

    ``rows`` / ``cols`` select the output pixels (default: all).
    """
    frames = np.asarray(frames, dtype=np.float64)
    h, w = frames.shape[-2:]
    out = 0.0
    for g, sign in zip(cfg.dog_taps, (1.0, -1.0)):
        out = out + sign * _separable(frames, conv_matrix(g, h, rows), conv_matrix(g, w, cols))
    return out


def temporal(dogs: np.ndarray, cfg: Config) -> np.ndarray:
    """Temporal Gabor of an ``(nt, H, W)`` window, oldest first -> ``(len(ft_pos), H, W)``.

    The output belongs to the window's centre frame (index ``nt // 2``).
    """
    if dogs.shape[0] != cfg.nt:
        raise ValueError(f"temporal window needs {cfg.nt} frames, got {dogs.shape[0]}")
    # Frame j of the window is x[c - k] with k = nt//2 - j: reverse the taps.
    w = cfg.temporal_taps[:, ::-1]
    return np.tensordot(w, dogs, axes=(1, 0))


def spatial_energy(it: np.ndarray, cfg: Config, rows=None, cols=None):
    """Motion energies of both channels from the temporal outputs ``it``.

    Returns ``(ex, ey)``, each ``(len(ft) * len(fs), R, C)`` at the chosen rows and
    columns, feature index ``iT * len(fs) + iS`` with ``ft`` ascending.
    """
    _, h, w = it.shape
    rows = np.arange(h) if rows is None else np.asarray(rows)
    cols = np.arange(w) if cols is None else np.asarray(cols)
    nfs = len(cfg.fs)
    c = cfg.ft_count
    ex = np.empty((2 * c + 1, nfs, len(rows), len(cols)))
    ey = np.empty_like(ex)
    # Horizontal channel: Gauss(y) then Gabor(x).  Vertical: Gauss(x) then Gabor(y).
    a_h = conv_matrix(cfg.gauss_s_taps, h, rows) @ it            # (F, R, W)
    a_v = it @ conv_matrix(cfg.gauss_s_taps, w, cols).T          # (F, H, C)
    for s, g in enumerate(cfg.gabor_s_taps):
        gx = conv_matrix(g, w, cols).T                            # (W, C)
        gy = conv_matrix(g, h, rows)                              # (R, H)
        for out, plus, minus in (
            (ex, a_h @ gx, a_h @ gx.conj()),
            (ey, gy @ a_v, gy.conj() @ a_v),
        ):
            out[c:, s] = np.abs(plus) ** 2
            out[c::-1, s] = np.abs(minus) ** 2
    shape = (-1, len(rows), len(cols))
    return ex.reshape(shape), ey.reshape(shape)


#: Scale of raw-energy features (exact in binary floating point).
RAW_SCALE = 2.0**30


def channel_features(energy: np.ndarray, cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel feature vectors and totals from ``(n_features, ...)`` energies.

    Returns ``(features, total)`` with features moved to the last axis.  With
    ``cfg.feature == "normalized"`` each energy becomes ``log2(E / sum E)``, which is
    invariant to image contrast.
    """
    total = energy.sum(axis=0)
    f = np.moveaxis(energy, 0, -1)
    tiny = np.finfo(np.float64).tiny
    log = np.log2(np.maximum(f, tiny))
    if cfg.feature == "normalized":
        f = log - np.log2(np.maximum(total, tiny))[..., None]
    else:
        # scikit-learn never splits between values closer than 1e-7 (its
        # FEATURE_THRESHOLD), and raw energies are of order 1e-5: scale them by a power
        # of two, which changes no comparison a tree makes.
        f = f * RAW_SCALE
    if cfg.opponent:
        # Motion opponency: log2 E(fS, +fT) - log2 E(fS, -fT) for fT > 0.
        nfs, c = len(cfg.fs), cfg.ft_count
        lg = log.reshape(*log.shape[:-1], 2 * c + 1, nfs)
        opp = lg[..., c + 1:, :] - lg[..., c - 1::-1, :]
        f = np.concatenate([f, opp.reshape(*log.shape[:-1], c * nfs)], axis=-1)
    return f, total


def forest_inputs(own: np.ndarray, other: np.ndarray, cfg: Config):
    """Forest input vectors ``(..., n_inputs)`` and own-channel totals for one channel.

    ``own`` and ``other`` are ``(n_features, ...)`` energies of the channel whose speed is
    wanted and of the orthogonal one.  With ``cfg.cross_channel`` the other channel's
    features follow the own ones, so a tree knows the perpendicular motion; the same
    trees still serve both channels (swap the roles for the vertical speed).
    """
    f, total = channel_features(own, cfg)
    if cfg.cross_channel:
        g, _ = channel_features(other, cfg)
        f = np.concatenate([f, g], axis=-1)
    return f, total
