"""The paper's evaluation protocols.

Flow (Section 3.1, Table 1, Figures 2-3)
    The 12 Middlebury images, gray 320x240; 15-frame sequences of four motion patterns
    (:data:`PATTERNS`); flow sampled at every 10th pixel (rows and columns 0, 10, 20, ...)
    that lies inside the valid interior (``cfg.margin`` from the edge) and is valid in
    the channels the error uses.  1-D translation: |vx - vx_true|; other patterns: the
    L2 distance of the flow vectors.  A pattern's MAE is the mean over its speed levels;
    the global MAE is the mean over the four patterns.
TTC (Section 3.2, Figure 4)
    Army, Dumptruck, Yosemite looming from 4.5 s at 30 fps; per output frame the global
    average of valid (clamped) TTC against the ground truth of its newest frame; RMS over
    the output frames whose true TTC lies in the table's range [ttc_min, ttc_max].
Real looming (Figure 5)
    Barron's NASA Coke-can frames at an assumed 30 fps: TTC per frame, its linear trend,
    and the RMS about the constant-approach line (slope -1 frame per frame).
"""

from __future__ import annotations

import math

import numpy as np

from . import ttc as ttc_mod
from .baselines import opencv_flow_ttc
from .config import Config
from .data import EVAL_IMAGES, TTC_IMAGES, eval_image, eval_source, nasa_frames
from .sequences import looming, rotation, sensor_noise, translation, ttc_looming

__all__ = ["PATTERNS", "PAPER", "pattern_levels", "evaluate_flow", "perpendicular_errors",
           "evaluate_ttc", "evaluate_real"]

#: Table 1 and Section 3.2 of the paper.
PAPER = {
    "voting": {"horizontal": 0.435, "translation2d": 0.712, "rotation": 0.815,
               "looming": 0.740, "global": 0.676},
    "forest": {"horizontal": 0.179, "translation2d": 0.320, "rotation": 0.519,
               "looming": 0.658, "global": 0.419},
    "ttc_rms_synthetic": 0.210,
    "ttc_rms_real": 0.365,
}

#: TTC of the first frame of the Section 3.2 looming sequences (s).
TTC0 = 4.5

PATTERNS = ("horizontal", "translation2d", "rotation", "looming")

#: Speed levels of the 2-D patterns (the paper gives three each without values): the
#: largest speed, in px/frame, over the sampled pixels.  2-D translation moves at
#: 30 deg + 30 deg x (image index); rotation and looming are about the frame centre.
LEVELS_2D = (2.0, 4.0, 6.0)


def pattern_levels(pattern: str) -> list:
    if pattern == "horizontal":
        return [float(v) for v in np.arange(-8.0, 8.0 + 1e-9, 0.5)]
    return list(LEVELS_2D)


def make_sequence(img: np.ndarray, pattern: str, level: float, index: int, n: int,
                  r_max: float):
    """Sequence of ``pattern`` at ``level``; ``r_max``: farthest sampled pixel from the centre."""
    if pattern == "horizontal":
        return translation(img, level, 0.0, n)
    if pattern == "translation2d":
        a = math.radians(30.0 + 30.0 * index)
        return translation(img, level * math.cos(a), level * math.sin(a), n)
    if pattern == "rotation":
        return rotation(img, level / r_max, n)
    return looming(img, level / r_max, n)


def sample_grid(cfg: Config, shape, step: int = 10):
    h, w = shape
    m = cfg.margin
    rows = np.array([r for r in range(0, h, step) if m <= r < h - m])
    cols = np.array([c for c in range(0, w, step) if m <= c < w - m])
    return rows, cols


def _flow_errors(models: dict, cfg: Config, index: int, name: str, patterns, step: int,
                 img=None):
    img = eval_image(name, cfg.image_size) if img is None else img
    rows, cols = sample_grid(cfg, img.shape, step)
    h, w = img.shape
    r_max = math.hypot(max(abs(rows - (h - 1) / 2)), max(abs(cols - (w - 1) / 2)))
    out = []
    for p in patterns:
        for lv in pattern_levels(p):
            seq = make_sequence(img, p, lv, index, cfg.nt, r_max)
            gx = seq.flow[0][np.ix_(rows, cols)]
            gy = seq.flow[1][np.ix_(rows, cols)]
            for mname, model in models.items():
                vx, vy, ox, oy = model.flow_window(seq.frames, rows, cols)
                if p == "horizontal":
                    err, ok = np.abs(vx - gx), ox
                else:
                    err, ok = np.hypot(vx - gx, vy - gy), ox & oy
                speed = np.hypot(gx, gy)
                out.append({"model": mname, "pattern": p, "level": lv, "image": name,
                            "abs_err_sum": float(err[ok].sum()), "n": int(ok.sum()),
                            "n_sampled": int(ok.size),
                            "speed_sum": float(speed[ok].sum())})
    return out


def evaluate_flow(models: dict, cfg: Config, images=EVAL_IMAGES, patterns=PATTERNS,
                  step: int = 10, jobs: int = 1, progress: bool = True,
                  arrays: dict | None = None) -> dict:
    """Table 1 / Figures 2-3 for each model in ``models`` (name -> model).

    ``arrays`` (name -> 320x240 image) replaces the Middlebury images, e.g. by
    :func:`~tauflow.model.data.validation_images` for choosing designs.
    """
    from joblib import Parallel, delayed
    from tqdm import tqdm

    if arrays is None:
        work = [(i, name, None) for i, name in enumerate(EVAL_IMAGES) if name in images]
    else:
        work = [(i, name, a) for i, (name, a) in enumerate(arrays.items())]
    rows = []
    with Parallel(n_jobs=jobs, return_as="generator") as par:
        it = par(delayed(_flow_errors)(models, cfg, i, n, patterns, step, a)
                 for i, n, a in work)
        for r in tqdm(it, total=len(work), desc="flow eval", unit="img", disable=not progress):
            rows.extend(r)
    result = {"protocol": {"images": [n for _, n, _ in work], "step": step,
                           "margin": cfg.margin, "nt": cfg.nt},
              "models": {}}
    for mname in models:
        per = {}
        for p in patterns:
            levels = []
            for lv in pattern_levels(p):
                sel = [r for r in rows if r["model"] == mname and r["pattern"] == p
                       and r["level"] == lv]
                n = sum(r["n"] for r in sel)
                levels.append({"level": lv,
                               "mae": sum(r["abs_err_sum"] for r in sel) / max(n, 1),
                               "coverage": n / max(sum(r["n_sampled"] for r in sel), 1)})
            per[p] = {"mae": float(np.mean([x["mae"] for x in levels])), "levels": levels}
        per["global"] = {"mae": float(np.mean([per[p]["mae"] for p in patterns]))}
        result["models"][mname] = per
    return result


def _perpendicular_one(model, cfg: Config, img, vxs, vys, step: int) -> list:
    rows, cols = sample_grid(cfg, img.shape, step)
    out = []
    for vx in vxs:
        for vy in vys:
            seq = translation(img, vx, vy, cfg.nt)
            ex, _, ok, _ = model.flow_window(seq.frames, rows, cols)
            e = (ex - vx)[ok]
            out.append((vx, vy, float(np.abs(e).sum()), float(e.sum()), int(e.size)))
    return out


def perpendicular_errors(model, cfg: Config, images: dict, vxs=(0.0, 3.0, 6.0),
                         vys=(0.0, 1.5, 3.0, 4.5, 6.0), step: int = 10,
                         jobs: int = 1) -> list:
    """The horizontal channel's error against the perpendicular speed: for each
    translation ``(vx, vy)`` of each image (name -> array), ``|vx_est - vx|`` and
    ``vx_est - vx`` over the Table 1 sample grid where the channel is valid.  Returns
    ``[{"vx", "vy", "mae", "bias", "n"}]`` pooled over the images.  (Why 2-D translation
    is the hardest pattern: the channel's energies are those of the x filters, and a
    motion across them changes the rows its Gauss window sums.)"""
    from joblib import Parallel, delayed

    parts = Parallel(n_jobs=jobs)(delayed(_perpendicular_one)(model, cfg, a, vxs, vys, step)
                                  for a in images.values())
    out = []
    for k, (vx, vy, *_) in enumerate(parts[0]):
        a = sum(p[k][2] for p in parts)
        b = sum(p[k][3] for p in parts)
        n = sum(p[k][4] for p in parts)
        out.append({"vx": vx, "vy": vy, "mae": a / max(n, 1), "bias": b / max(n, 1), "n": n})
    return out


# --- TTC -----------------------------------------------------------------------------
def _rms(est: dict, gt: np.ndarray, cfg: Config):
    ks = [k for k, v in est.items() if cfg.ttc_min - 1e-9 <= gt[k] <= cfg.ttc_max + 1e-9]
    d = np.array([est[k] - gt[k] for k in ks if np.isfinite(est[k])])
    return (float(np.sqrt(np.mean(d**2))) if d.size else float("nan")), len(d), len(ks)


def _ttc_one(model, cfg: Config, name: str, baselines: bool, frames_limit: int | None,
             every: int = 1, baseline_cal: dict | None = None, noise: tuple = (0.0, 0.0),
             seed: int = 0):
    seq = ttc_looming(eval_source(name), shape=cfg.image_size, ttc0=TTC0, fps=cfg.fps)
    frames = seq.frames if frames_limit is None else seq.frames[:frames_limit]
    if any(noise):
        frames = sensor_noise(frames, *noise, seed=seed)
    est, est_md, est_eq5, masks, valid_frac = {}, {}, {}, {}, {}
    for r in model.run(frames, every=every):
        est[r.frame] = ttc_mod.global_ttc(r.ttc, cfg)
        est_md[r.frame] = ttc_mod.mean_div_ttc(r.div_s, r.div_valid, cfg, model.cal)
        if model.cal is not None:
            est_eq5[r.frame] = ttc_mod.global_ttc(
                ttc_mod.ttc_seconds(r.div_s, r.div_valid, cfg), cfg)
        masks[r.frame] = r.flow_valid
        valid_frac[r.frame] = float(np.isfinite(ttc_mod.heat_value(r.ttc, cfg)).mean())
    res = {"model": dict(zip(("rms", "n", "n_range"), _rms(est, seq.ttc, cfg))),
           "model (mean div)": dict(zip(("rms", "n", "n_range"), _rms(est_md, seq.ttc, cfg))),
           "frames": sorted(est), "gt": [float(seq.ttc[k]) for k in sorted(est)],
           "est": {"model": [est[k] for k in sorted(est)],
                   "model (mean div)": [est_md[k] for k in sorted(est)]},
           "valid_fraction": [valid_frac[k] for k in sorted(est)]}
    if est_eq5:
        res["model (paper's Eq. 5)"] = dict(zip(("rms", "n", "n_range"),
                                                _rms(est_eq5, seq.ttc, cfg)))
        res["est"]["model (paper's Eq. 5)"] = [est_eq5[k] for k in sorted(est)]
    if baselines:
        for m in ("farneback", "dis"):
            cals = {m: None}
            if baseline_cal and m in baseline_cal:
                cals[f"{m} (calibrated)"] = baseline_cal[m]
            for label, cal in cals.items():
                e = opencv_flow_ttc(frames, cfg, m, masks, cal)
                res[label] = dict(zip(("rms", "n", "n_range"), _rms(e, seq.ttc, cfg)))
                res["est"][label] = [e[k] for k in sorted(est)]
    return name, res


def evaluate_ttc(model, cfg: Config, images=TTC_IMAGES, baselines: bool = True,
                 jobs: int = 1, frames_limit: int | None = None, progress: bool = True,
                 every: int = 1, noise: float = 0.0, flicker: float = 0.0):
    """Figure 4: per-sequence and pooled RMS of the global TTC, with OpenCV baselines
    (:mod:`tauflow.model.baselines`).

    ``every``: evaluate every n-th output frame only (width sweeps).  ``noise``,
    ``flicker``: the frames through :func:`~tauflow.model.sequences.sensor_noise`
    (Gaussian noise of that many grey levels, brightness +-flicker per frame), seeded
    by the sequence's index, so each setting sees the same noise."""
    from joblib import Parallel, delayed
    from tqdm import tqdm

    seqs = {}
    stored = (getattr(model.forest, "meta", None) or {}).get("ttc_calibration") or {}
    bcal = {m: ttc_mod.Calibration.from_dict(stored[m]) for m in ("farneback", "dis")
            if m in stored}
    with Parallel(n_jobs=jobs, return_as="generator") as par:
        it = par(delayed(_ttc_one)(model, cfg, n, baselines, frames_limit, every, bcal,
                                   (noise, flicker), i)
                 for i, n in enumerate(images))
        for name, r in tqdm(it, total=len(images), desc="ttc eval", unit="seq",
                            disable=not progress):
            seqs[name] = r
    pooled = {}
    methods = ["model", "model (mean div)"]
    if all("model (paper's Eq. 5)" in r for r in seqs.values()):
        methods.append("model (paper's Eq. 5)")
    if baselines:
        methods += [m for m in ("farneback", "farneback (calibrated)", "dis", "dis (calibrated)")
                    if all(m in r for r in seqs.values())]
    for m in methods:
        sq, n = 0.0, 0
        for r in seqs.values():
            if r[m]["n"]:
                sq += r[m]["rms"] ** 2 * r[m]["n"]
                n += r[m]["n"]
        pooled[m] = math.sqrt(sq / n) if n else float("nan")
    return {"sequences": seqs, "pooled_rms": pooled,
            "protocol": {"ttc0": TTC0, "fps": cfg.fps, "range": [cfg.ttc_min, cfg.ttc_max],
                         "every": every, "noise": noise, "flicker": flicker}}


def _trend(ks: np.ndarray, est: np.ndarray, fps: float) -> dict:
    ok = np.isfinite(est)
    if ok.sum() < 2:
        return {"slope_s_per_frame": float("nan"), "intercept": float("nan"),
                "rms_about_constant_approach": float("nan")}
    slope, icpt = np.polyfit(ks[ok], est[ok], 1)
    # Constant approach: TTC falls one frame per frame; fit only the offset.
    off = np.mean(est[ok] + ks[ok] / fps)
    resid = est[ok] - (off - ks[ok] / fps)
    return {"slope_s_per_frame": float(slope), "intercept": float(icpt),
            "rms_about_constant_approach": float(np.sqrt(np.mean(resid**2)))}


def evaluate_real(model, cfg: Config, fps: float = 30.0) -> dict:
    """Figure 5 analogue on the NASA Coke-can sequence.

    Besides the paper's global average of clamped TTC, the TTC of the frame's mean
    valid divergence is reported unclamped (the sequence's TTC lies near or beyond the
    table's 5 s at 30 fps).
    """
    frames = nasa_frames()
    c = cfg.replace(fps=fps)
    ks, est, est_div = [], [], []
    for r in model.run(frames):
        ks.append(r.frame)
        t = r.ttc if fps == cfg.fps else ttc_mod.ttc_seconds(r.div_s, r.div_valid, c, model.cal)
        est.append(ttc_mod.global_ttc(t, c))
        est_div.append(ttc_mod.mean_div_ttc(r.div_s, r.div_valid, c, model.cal))
    ks = np.array(ks)
    out = {"frames": ks.tolist(), "est": est, "est_mean_div": est_div, "fps": fps,
           "expected_slope": -1.0 / fps}
    out.update(_trend(ks, np.array(est), fps))
    out["mean_div"] = _trend(ks, np.array(est_div), fps)
    return out
