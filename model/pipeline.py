"""The float golden model: 8-bit gray frames in, flow, divergence and TTC out.

``FloatModel.run(frames)`` is the streaming form: it yields one :class:`FrameResult`
per input frame once ``nt`` frames have arrived, belonging to the newest frame of its
window (by a :class:`~tauflow.model.stream.Stream`: each frame's work done once, banded
filters, threads).  ``FloatModel.run_reference`` is the direct form it is tested
against (each window's energies by the stage functions of :mod:`~tauflow.model.energy`,
the forest walked in NumPy).  ``FloatModel.flow_window`` computes the flow of one
``nt``-frame window at chosen pixels (what the evaluation uses).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from . import energy, ttc
from .config import Config
from .forest import Forest

__all__ = ["FloatModel", "FrameResult", "voting_weights", "vote"]


def inside_mask(cfg: Config, shape, rows=None, cols=None) -> np.ndarray:
    """True at the chosen pixels at least ``cfg.margin`` from the frame edge (flow
    nearer the edge sees the filters' zero padding and is invalid)."""
    h, w = shape
    m = cfg.margin
    rows = np.arange(h) if rows is None else np.asarray(rows)
    cols = np.arange(w) if cols is None else np.asarray(cols)
    return (((rows >= m) & (rows < h - m))[:, None]
            & ((cols >= m) & (cols < w - m))[None, :])


def calibration_of(forest, cfg: Config):
    """The TTC calibration stored with ``forest`` when ``cfg`` asks for it, else None."""
    if forest is None or not cfg.ttc_calibrated:
        return None
    meta = getattr(forest, "meta", None) or {}
    return ttc.Calibration.from_dict((meta.get("ttc_calibration") or {}).get("model"))


def voting_weights(cfg: Config) -> np.ndarray:
    """(n_features, n_speeds) weights of Eq. (6) for the candidate speeds."""
    fs, ft = cfg.feature_freqs.T
    v = cfg.vote_speeds[None, :]
    num = (fs[:, None] * v + ft[:, None]) ** 2
    den = 2.0 * np.maximum(cfg.vote_eps, (fs[:, None] * v) ** 2 + ft[:, None] ** 2)
    return np.exp(-num / den)


def vote(energies: np.ndarray, cfg: Config, weights: np.ndarray | None = None) -> np.ndarray:
    """Weighted voting (Eq. 6): the candidate speed with the most votes, per row."""
    w = voting_weights(cfg) if weights is None else weights
    return cfg.vote_speeds[np.argmax(energies @ w, axis=-1)]


@dataclass
class FrameResult:
    """Outputs for the window whose newest input frame is ``frame``; every map is on
    the probe grid (``Config.stride``; the whole frame at stride 1).

    ``vx``, ``vy`` (px/frame), ``valid_x``, ``valid_y``; ``div`` (1/frame) and ``div_ok``;
    ``div_s`` smoothed and ``div_valid``; ``ttc`` in seconds (NaN invalid, inf receding).
    ``codes``: the integer outputs, from the fixed-point model only.
    """

    frame: int
    vx: np.ndarray
    vy: np.ndarray
    valid_x: np.ndarray
    valid_y: np.ndarray
    div: np.ndarray
    div_ok: np.ndarray
    div_s: np.ndarray
    div_valid: np.ndarray
    ttc: np.ndarray
    codes: dict | None = field(default=None, repr=False)

    @property
    def valid(self) -> np.ndarray:
        return self.div_valid

    @property
    def flow_valid(self) -> np.ndarray:
        return self.valid_x & self.valid_y


class FloatModel:
    """Float reference of the whole algorithm.

    Parameters
    ----------
    cfg : Config
    forest : Forest, optional
        Needed unless ``method == "voting"``.
    method : "forest" or "voting"
    """

    def __init__(self, cfg: Config, forest: Forest | None = None, method: str = "forest"):
        if method not in ("forest", "voting"):
            raise ValueError(f"method must be 'forest' or 'voting', got {method!r}")
        if method == "forest":
            if forest is None:
                raise ValueError("the forest method needs a forest")
            fc = forest.config
            if ((fc.n_inputs, fc.feature, fc.opponent, fc.cross_channel)
                    != (cfg.n_inputs, cfg.feature, cfg.opponent, cfg.cross_channel)):
                raise ValueError("forest was trained on other features than this configuration's")
        self.cfg = cfg
        self.forest = forest
        self.method = method
        self._weights = voting_weights(cfg) if method == "voting" else None
        self.cal = calibration_of(forest, cfg)

    is_fixed = False

    # --- stages ------------------------------------------------------------------
    def dog(self, frame: np.ndarray) -> np.ndarray:
        return energy.dog(energy.to_float(frame), self.cfg)

    def stream_taps(self) -> dict:
        """The filters, for :mod:`~tauflow.model.stream`: DoG Gaussians, spatial Gauss,
        Gabor real and imaginary parts (``(len(fs), ns)``), temporal taps (``(len(ft_pos),
        nt)``), the energy threshold."""
        cfg = self.cfg
        return {"dog": cfg.dog_taps, "gauss": cfg.gauss_s_taps,
                "gabor_re": cfg.gabor_s_taps.real, "gabor_im": cfg.gabor_s_taps.imag,
                "temporal_re": cfg.temporal_taps.real, "temporal_im": cfg.temporal_taps.imag,
                "threshold": cfg.energy_threshold}

    def inside(self, shape) -> np.ndarray:
        """:func:`inside_mask` of a whole frame."""
        return inside_mask(self.cfg, shape)

    def vote(self, e: np.ndarray) -> np.ndarray:
        """Eq. (6) for rows of energies ``(n, n_features)``."""
        return vote(e, self.cfg, self._weights)

    def energies(self, dogs: np.ndarray, rows=None, cols=None):
        """Raw energies ``(ex, ey)`` of both channels, ``(n_features, R, C)``."""
        it = energy.temporal(dogs, self.cfg)
        return energy.spatial_energy(it, self.cfg, rows, cols)

    def speed(self, e: np.ndarray, other: np.ndarray,
              reference: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Speed and validity of one channel from its ``(n_features, R, C)`` energies
        (``other``: the orthogonal channel's).  ``reference``: the NumPy forest walk
        (``Forest.predict``) instead of the compiled one (the same results)."""
        feats, total = energy.forest_inputs(e, other, self.cfg)
        shape = total.shape
        if self.method == "voting":
            v = vote(np.moveaxis(e, 0, -1).reshape(-1, e.shape[0]), self.cfg, self._weights)
        else:
            predict = self.forest.predict if reference else self.forest.predict_fast
            v = predict(feats.reshape(-1, feats.shape[-1]))
        return v.reshape(shape), total >= self.cfg.energy_threshold

    def flow_from_dogs(self, dogs, rows=None, cols=None, reference: bool = False):
        ex, ey = self.energies(dogs, rows, cols)
        vx, ok_x = self.speed(ex, ey, reference)
        vy, ok_y = self.speed(ey, ex, reference)
        inside = inside_mask(self.cfg, dogs.shape[-2:], rows, cols)
        return vx, vy, ok_x & inside, ok_y & inside

    def flow_window(self, frames: np.ndarray, rows=None, cols=None):
        """``(vx, vy, valid_x, valid_y)`` of an ``(nt, H, W)`` uint8 window at its centre."""
        frames = np.asarray(frames)
        if frames.shape[0] != self.cfg.nt:
            raise ValueError(f"a window is {self.cfg.nt} frames, got {frames.shape[0]}")
        dogs = energy.dog(energy.to_float(frames), self.cfg)
        return self.flow_from_dogs(dogs, rows, cols)

    def from_flow(self, index, vx, vy, valid_x, valid_y) -> FrameResult:
        """The result of whole-frame flow: sampled on the probe grid (``cfg.stride``),
        then divergence, smoothing and TTC there."""
        g = self.cfg.grid
        vx, vy, valid_x, valid_y = g(vx), g(vy), g(valid_x), g(valid_y)
        div, ok = ttc.divergence(vx, vy, valid_x, valid_y, self.cfg.stride)
        div_s, valid = ttc.smooth(div, ok, self.cfg)
        t = ttc.ttc_seconds(div_s, valid, self.cfg, self.cal)
        return FrameResult(index, vx, vy, valid_x, valid_y, div, ok, div_s, valid, t)

    def window_result(self, index: int, dogs: np.ndarray, reference: bool = False) -> FrameResult:
        """The :class:`FrameResult` of a full window of DoG frames."""
        return self.from_flow(index, *self.flow_from_dogs(dogs, reference=reference))

    def stream(self, jobs: int | None = None, keep_energies: bool = False,
               fast: bool = True):
        """A :class:`~tauflow.model.stream.Stream`: push frames one at a time
        (``fast``: the compiled per-pixel kernels; false: the NumPy form they replaced)."""
        from .stream import Stream
        return Stream(self, jobs, keep_energies, fast)

    def run(self, frames, progress=None, every: int = 1, jobs: int | None = None,
            fast: bool = True):
        """Yield a :class:`FrameResult` for each frame from the ``nt``-th on (every
        ``every``-th of them only, when set), one frame at a time through a
        :class:`~tauflow.model.stream.Stream` (``jobs`` threads, ``fast`` kernels)."""
        nt = self.cfg.nt
        with self.stream(jobs, fast=fast) as s:
            for k, f in enumerate(frames):
                res = s.push(f, compute=k >= nt - 1 and (k - nt + 1) % every == 0)
                if res is not None:
                    if progress is not None:
                        progress(k)
                    yield res

    def run_reference(self, frames, progress=None, every: int = 1):
        """:meth:`run` by the direct form: each window's DoG frames stacked and filtered
        by the stage functions (dense filter matrices), the forest walked in NumPy.
        The previous implementation, kept as the reference of the tests and of
        ``tauflow bench``."""
        window = deque(maxlen=self.cfg.nt)
        for k, f in enumerate(frames):
            window.append(self.dog(f))
            if len(window) == self.cfg.nt and (k - self.cfg.nt + 1) % every == 0:
                res = self.window_result(k, np.stack(window), reference=True)
                if progress is not None:
                    progress(k)
                yield res
