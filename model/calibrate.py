"""Calibration of the TTC table to the flow estimator's bias: ``tauflow calibrate``.

Why: the forest's flow is the conditional mean of speed given the energies.  Where the
energies resolve speed poorly (small speeds: fT steps of 0.05 cycle/frame over NT = 15
frames) it shrinks toward zero: on validation translations the mean estimate is 0.69 of
the true speed at 0.25 px/frame, 0.85 at 0.5, 0.97 at 1 (the paper preset's raw
energies: 0.23, 0.55, 0.70).  A looming object's divergence is then low, the more so the
longer the TTC, and Eq. (5), ``TTC = 2 / div - NT/2``, which assumes an unbiased
divergence, reads TTC long.

What: the table maps the smoothed divergence ``d`` through the true divergence it
stands for, ``g(d) = a * d0 * (d / d0) ** c`` (``d0 = 0.02``/frame, about 3 s), before
Eq. (5).  ``a`` and ``c`` minimise the squared error of the per-frame global TTC (the
Figure 4 estimator) on the Section 3.2 looming sequences of the *validation* views of
the training photographs (:func:`~tauflow.model.data.validation_images`): never the
evaluation images.  The hardware cost is nil: the table's divergence thresholds move.
``a = 1, c = 1`` is the paper's table.

The map itself, :class:`~tauflow.model.ttc.Calibration`, lives with the TTC code it
parameterises; this module is its fit.  The fit is stored in the forest file's
``meta["ttc_calibration"]`` (it belongs to the forest it corrects);
``Config.ttc_calibrated`` turns its use on or off.  The OpenCV baselines of the
evaluation (:mod:`tauflow.model.baselines`) get the same treatment (their own fit on the
same sequences), so the comparison stays fair.
"""

from __future__ import annotations

import math

import numpy as np

from . import ttc
from .baselines import opencv_flow_div
from .config import Config
from .evaluate import TTC0
from .sequences import sensor_noise, ttc_looming
from .ttc import IDENTITY, Calibration

__all__ = ["collect", "fit", "frame_rms", "calibrate"]


def _frame_ttc(samples: np.ndarray, cal: Calibration, cfg: Config) -> float:
    """The Figure 4 estimator on a frame's valid smoothed divergences."""
    t = ttc.ttc_seconds(samples, np.ones(samples.shape, bool), cfg, cal)
    return ttc.global_ttc(t, cfg)


def _collect_one(model, cfg: Config, name: str, img, every: int, per_frame: int, seed: int,
                 baselines: bool = True, noise: float = 0.0, flicker: float = 0.0):
    seq = ttc_looming(img, shape=cfg.image_size, ttc0=TTC0, fps=cfg.fps)
    frames = sensor_noise(seq.frames, noise, flicker, seed) if noise or flicker else seq.frames
    rng = np.random.default_rng(seed)
    out = {"model": [], "farneback": [], "dis": []}
    masks = {}
    for r in model.run(frames, every=every):
        gt = float(seq.ttc[r.frame])
        if not cfg.ttc_min - 0.5 <= gt <= cfg.ttc_max + 0.5:
            continue
        d = r.div_s[r.div_valid]
        if d.size:
            out["model"].append((gt, rng.choice(d, min(per_frame, d.size), replace=False)))
        masks[r.frame] = (gt, r.flow_valid)
    for m in ("farneback", "dis") if baselines else ():
        maps = opencv_flow_div(frames, cfg, m, {k: v for k, (_, v) in masks.items()})
        for k, (div_s, valid) in maps.items():
            d = div_s[valid]
            if d.size:
                out[m].append((masks[k][0], rng.choice(d, min(per_frame, d.size), replace=False)))
    return name, out


def collect(model, cfg: Config, images, every: int = 3, per_frame: int = 3000,
            jobs: int = 2, progress: bool = True, baselines: bool = True,
            noise: float = 0.0, flicker: float = 0.0) -> dict:
    """Per method, a list of ``(true TTC, sample of valid smoothed divergences)``; the
    OpenCV methods' lists empty without ``baselines``.  ``noise``, ``flicker``: the
    sequences through :func:`~tauflow.model.sequences.sensor_noise` first (sequence
    ``i`` seeded ``i``)."""
    from joblib import Parallel, delayed
    from tqdm import tqdm

    data: dict = {"model": [], "farneback": [], "dis": []}
    with Parallel(n_jobs=jobs, return_as="generator") as par:
        it = par(delayed(_collect_one)(model, cfg, n, img, every, per_frame, i, baselines,
                                       noise, flicker)
                 for i, (n, img) in enumerate(images))
        for _, out in tqdm(it, total=len(images), desc="calibration", unit="seq",
                           disable=not progress):
            for k, v in out.items():
                data[k].extend(v)
    return data


def _in_range(frames: list, cfg: Config) -> list:
    sel = [(gt, d) for gt, d in frames if cfg.ttc_min <= gt <= cfg.ttc_max]
    if not sel:
        raise ValueError("no calibration frames in the table's range")
    return sel


def frame_rms(frames: list, cal: Calibration, cfg: Config) -> float:
    """RMS of the per-frame global TTC through ``cal`` against the truth, over the
    frames of :func:`collect` whose true TTC is in the table's range."""
    e = np.array([_frame_ttc(d, cal, cfg) - gt for gt, d in _in_range(frames, cfg)])
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e**2))) if e.size else float("inf")


def fit(frames: list, cfg: Config, latency: float | None = None) -> tuple[Calibration, dict]:
    """Least-squares ``(a, c)`` of the per-frame global TTC over frames with true TTC in
    the table's range; returns the calibration and the RMS before and after."""
    from scipy.optimize import minimize

    c = cfg if latency is None else cfg.replace(latency_frames=latency)
    sel = _in_range(frames, cfg)

    def rms(cal):
        return frame_rms(sel, cal, c)

    res = minimize(lambda p: rms(Calibration(math.exp(p[0]), p[1])), x0=[0.0, 1.0],
                   method="Nelder-Mead", options={"xatol": 1e-4, "fatol": 1e-6})
    cal = Calibration(math.exp(res.x[0]), float(res.x[1]))
    return cal, {"rms_before": rms(IDENTITY), "rms_after": rms(cal), "frames": len(sel)}


def calibrate(model, cfg: Config, images, every: int = 3, jobs: int = 2,
              progress: bool = True) -> dict:
    """Fit the model's and the OpenCV baselines' calibrations on ``images``."""
    data = collect(model, cfg, images, every=every, jobs=jobs, progress=progress)
    out = {}
    for m, frames in data.items():
        cal, info = fit(frames, cfg, latency=None if m == "model" else 0.5)
        out[m] = {**cal.as_dict(), **info}
    out["images"] = [n for n, _ in images]
    out["every"] = every
    return out
