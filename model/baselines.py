"""The OpenCV baselines of the TTC evaluation: two-frame Farneback and DIS flow.

Their divergence and smoothing stages are the model's (:mod:`tauflow.model.ttc`), so only
the flow differs.  Used by :func:`tauflow.model.evaluate.evaluate_ttc` (Figure 4's
comparison) and by :mod:`tauflow.model.calibrate` (the baselines' own calibration fit).
"""

from __future__ import annotations

import numpy as np

from . import ttc as ttc_mod
from .config import Config

__all__ = ["opencv_flow_div", "opencv_flow_ttc"]


def opencv_flow_div(frames: np.ndarray, cfg: Config, method: str, masks: dict) -> dict:
    """Per frame ``(div_s, valid)`` from OpenCV two-frame flow (Farneback or DIS).

    The divergence and smoothing stages are the model's; flow validity is the model's
    own flow validity at the same output frame (``masks``: frame -> bool map, on the
    probe grid of ``cfg.stride`` like the flow sampled here), so both methods average
    over the same pixels.
    """
    import cv2

    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM) if method == "dis" else None
    out = {}
    for k, mask in masks.items():
        a, b = frames[k - 1], frames[k]
        if method == "farneback":
            f = cv2.calcOpticalFlowFarneback(a, b, None, 0.5, 4, 21, 5, 7, 1.5, 0)
        else:
            f = dis.calc(a, b, None)
        fx, fy = (cfg.grid(f[..., i].astype(np.float64)) for i in (0, 1))
        div, ok = ttc_mod.divergence(fx, fy, mask, mask, cfg.stride)
        out[k] = ttc_mod.smooth(div, ok, cfg)
    return out


def opencv_flow_ttc(frames: np.ndarray, cfg: Config, method: str, masks: dict, cal=None):
    """Per-frame global TTC from OpenCV flow (:func:`opencv_flow_div`).  Two-frame flow
    describes the instant half a frame before the newest frame: latency 0.5 frame."""
    c = cfg.replace(latency_frames=0.5)
    return {k: ttc_mod.global_ttc(ttc_mod.ttc_seconds(d, v, c, cal), c)
            for k, (d, v) in opencv_flow_div(frames, cfg, method, masks).items()}
