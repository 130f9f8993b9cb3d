"""The float golden model: 8-bit gray frames in, flow, divergence and TTC out.

``FloatModel.run(frames)`` is the streaming form: it yields one :class:`FrameResult`
per input frame once ``nt`` frames have arrived, belonging to the newest frame of its
window.  ``FloatModel.flow_window`` computes the flow of one ``nt``-frame window at
chosen pixels (what the evaluation uses).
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
    """Outputs for the window whose newest input frame is ``frame``.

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

    # --- stages ------------------------------------------------------------------
    def dog(self, frame: np.ndarray) -> np.ndarray:
        return energy.dog(energy.to_float(frame), self.cfg)

    def energies(self, dogs: np.ndarray, rows=None, cols=None):
        """Raw energies ``(ex, ey)`` of both channels, ``(n_features, R, C)``."""
        it = energy.temporal(dogs, self.cfg)
        return energy.spatial_energy(it, self.cfg, rows, cols)

    def speed(self, e: np.ndarray, other: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Speed and validity of one channel from its ``(n_features, R, C)`` energies
        (``other``: the orthogonal channel's)."""
        feats, total = energy.forest_inputs(e, other, self.cfg)
        shape = total.shape
        if self.method == "voting":
            v = vote(np.moveaxis(e, 0, -1).reshape(-1, e.shape[0]), self.cfg, self._weights)
        else:
            v = self.forest.predict(feats.reshape(-1, feats.shape[-1]))
        return v.reshape(shape), total >= self.cfg.energy_threshold

    def flow_from_dogs(self, dogs, rows=None, cols=None):
        ex, ey = self.energies(dogs, rows, cols)
        vx, ok_x = self.speed(ex, ey)
        vy, ok_y = self.speed(ey, ex)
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
        div, ok = ttc.divergence(vx, vy, valid_x, valid_y)
        div_s, valid = ttc.smooth(div, ok, self.cfg)
        t = ttc.ttc_seconds(div_s, valid, self.cfg, self.cal)
        return FrameResult(index, vx, vy, valid_x, valid_y, div, ok, div_s, valid, t)

    def window_result(self, index: int, dogs: np.ndarray) -> FrameResult:
        """The :class:`FrameResult` of a full window of DoG frames."""
        return self.from_flow(index, *self.flow_from_dogs(dogs))

    def run(self, frames, progress=None, every: int = 1):
        """Yield a :class:`FrameResult` for each frame from the ``nt``-th on (every
        ``every``-th of them only, when set)."""
        window = deque(maxlen=self.cfg.nt)
        for k, f in enumerate(frames):
            window.append(self.dog(f))
            if len(window) == self.cfg.nt and (k - self.cfg.nt + 1) % every == 0:
                res = self.window_result(k, np.stack(window))
                if progress is not None:
                    progress(k)
                yield res
