"""Bit-width sweep of the fixed-point model: ``tauflow fixed sweep``.

Each variant narrows (or widens) one group of formats of the default
:class:`~tauflow.model.config.Formats` and measures, against the float model on the
same run: the global MAE of the Table 1 protocol (12 Middlebury images) and the pooled
TTC RMS of Figure 4 (every ``every``-th output frame).  The chosen default is the
narrowest setting of each group that stays within 2% (relative) of the float model.
``--validation N`` measures instead, on validation sequences only, each variant's
per-pixel distance from the float flow (:func:`run_validation_sweep`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .config import Config, Fmt

__all__ = ["VARIANTS", "variant_formats", "run_sweep", "run_validation_sweep",
           "validation_sequences", "float_difference"]


def _coef(w):
    return {"dog_coef": Fmt(w, w - 2), "temporal_coef": Fmt(w, w - 1),
            "spatial_coef": Fmt(w, w - 1)}


def _spatial(w, f):
    return {"spatial_mid": Fmt(w, f), "spatial": Fmt(w, f)}


def _flow(w, f):
    """The flow (the trees' average) ``w`` bits; the leaves keep their 2 more integer
    bits (a boosted forest's leaves span ``n_trees`` times a tree's value)."""
    return {"leaf": Fmt(w + 2, f), "flow": Fmt(w, f)}


#: name -> changes to the default formats (one group at a time).
VARIANTS = {
    "default": {},
    "coefficients 12 bit": _coef(12),
    "DoG word 10 bit (sQ6.3)": {"dog": Fmt(10, 3)},
    "DoG word 8 bit (sQ5.2)": {"dog": Fmt(8, 2)},
    "DoG word 8 bit (sQ6.1)": {"dog": Fmt(8, 1)},
    "temporal 12 bit (sQ7.4)": {"temporal": Fmt(12, 4)},
    "temporal 13 bit (sQ7.5)": {"temporal": Fmt(13, 5)},
    "temporal 14 bit (sQ7.6)": {"temporal": Fmt(14, 6)},
    "spatial Gauss 14 bit (sQ7.6)": {"spatial_mid": Fmt(14, 6)},
    "spatial Gauss 15 bit (sQ7.7)": {"spatial_mid": Fmt(15, 7)},
    "spatial Gauss 12 bit (sQ7.4)": {"spatial_mid": Fmt(12, 4)},
    "spatial Gauss 13 bit (sQ7.5)": {"spatial_mid": Fmt(13, 5)},
    "line words: temporal 12, Gauss 12": {"temporal": Fmt(12, 4), "spatial_mid": Fmt(12, 4)},
    "line words: temporal 12, Gauss 13": {"temporal": Fmt(12, 4), "spatial_mid": Fmt(13, 5)},
    "line words: temporal 13, Gauss 14": {"temporal": Fmt(13, 5), "spatial_mid": Fmt(14, 6)},
    "line words: temporal 14, Gauss 15": {"temporal": Fmt(14, 6), "spatial_mid": Fmt(15, 7)},
    "spatial 14 bit (sQ7.6)": _spatial(14, 6),
    "spatial 12 bit (sQ7.4)": _spatial(12, 4),
    "log2 8/8 bits": {"log_frac": 8, "log_mantissa": 8},
    "log2 6/6 bits": {"log_frac": 6, "log_mantissa": 6},
    "flow 10 bit (sQ4.5), leaf 12": _flow(10, 5),
    "shift-add average: paper's 3 terms": {"avg_max_error": 0.02},
    "divergence sQ5.14": {"div": Fmt(20, 14)},
    "log2 6/6 + flow 10 bit together": {"log_frac": 6, "log_mantissa": 6,
                                             **_flow(10, 5)},
    "Gauss first, Gauss word 12 bit (sQ7.4)": {"gauss_first": True, "gauss_dog": Fmt(12, 4)},
    "Gauss first, Gauss word 13 bit (sQ7.5)": {"gauss_first": True, "gauss_dog": Fmt(13, 5)},
    "Gauss first, Gauss word 14 bit (sQ7.6)": {"gauss_first": True, "gauss_dog": Fmt(14, 6)},
    "Gauss first, Gauss word 16 bit (sQ7.8)": {"gauss_first": True, "gauss_dog": Fmt(16, 8)},
}


def validation_sequences(cfg: Config, views: int) -> list:
    """Three ``nt``-frame sequences of each of ``views`` validation views (never an
    evaluation image): a translation, a looming and a rotation."""
    from . import data, sequences
    seqs = []
    for k, (_, img) in enumerate(data.validation_images(views)):
        seqs.append(sequences.translation(img, 1.3 - 0.5 * k, 0.4 * k - 0.6, cfg.nt).frames)
        seqs.append(sequences.looming(img, 0.02, cfg.nt).frames)
        seqs.append(sequences.rotation(img, 0.01, cfg.nt).frames)
    return seqs


def float_difference(model, reference: list, seqs: list) -> dict:
    """``model``'s flow against the float model's results ``reference`` on ``seqs``:
    the mean ``|fixed - float|`` (px/frame, both components, where both are valid) and
    the pixels whose validity differs."""
    d, n, vd = 0.0, 0, 0
    for frames, r0 in zip(seqs, reference):
        r = list(model.run(frames))[-1]
        ok = r.flow_valid & r0.flow_valid
        d += float(np.abs(r.vx[ok] - r0.vx[ok]).sum() + np.abs(r.vy[ok] - r0.vy[ok]).sum())
        n += 2 * int(ok.sum())
        vd += int((r.flow_valid != r0.flow_valid).sum())
    return {"mean_abs_diff": d / max(n, 1), "validity_differs": vd}


def run_validation_sweep(cfg: Config, out: Path, views: int = 4, only=None) -> dict:
    """Each variant's :func:`float_difference` on :func:`validation_sequences`, the
    measure that chooses a word width without an evaluation image
    (``tauflow fixed sweep --validation N``; ``<out>/sweep-validation.json``)."""
    from .fixed import FixedModel
    from .forest import load_default
    from .pipeline import FloatModel

    forest = load_default(cfg)
    names = only or list(VARIANTS)
    seqs = validation_sequences(cfg, views)
    ref = [list(FloatModel(cfg, forest).run(f))[-1] for f in seqs]
    rows = {}
    print(f"{'variant':<40} {'|fixed - float|':>16} {'validity differs':>17}", flush=True)
    for name in names:
        r = float_difference(FixedModel(cfg.replace(fx=variant_formats(cfg, name)), forest),
                             ref, seqs)
        rows[name] = r
        print(f"{name:<40} {r['mean_abs_diff']:16.4f} {r['validity_differs']:17d}", flush=True)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep-validation.json").write_text(
        json.dumps({"views": views, "sequences": len(seqs), "rows": rows}, indent=1) + "\n")
    return rows


def variant_formats(cfg: Config, name: str):
    return cfg.fx.replace(**VARIANTS[name])


def run_sweep(cfg: Config, out: Path, jobs: int = 2, every: int = 4, only=None,
              progress: bool = True) -> dict:
    from . import evaluate
    from .fixed import FixedModel
    from .forest import load_default
    from .pipeline import FloatModel

    forest = load_default(cfg)
    names = only or list(VARIANTS)
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        raise ValueError(f"unknown sweep variants {unknown}; known: {', '.join(VARIANTS)}")
    out.mkdir(parents=True, exist_ok=True)
    path = out / "sweep.json"
    rows = json.loads(path.read_text()) if path.exists() else {}

    def measure(model):
        fl = evaluate.evaluate_flow({"m": model}, model.cfg, jobs=jobs, progress=progress)
        tt = evaluate.evaluate_ttc(model, model.cfg, baselines=False, jobs=jobs,
                                   progress=progress, every=every)
        return {"mae": fl["models"]["m"]["global"]["mae"],
                "ttc_rms": tt["pooled_rms"]["model"]}

    if "float" not in rows or rows["float"].get("every") != every:
        rows["float"] = {**measure(FloatModel(cfg, forest)), "every": every}
        path.write_text(json.dumps(rows, indent=1) + "\n")
    ref = rows["float"]
    print(f"{'variant':<38} {'MAE':>7} {'rel':>7} {'TTC RMS':>8} {'rel':>7}", flush=True)
    print(f"{'float model':<38} {ref['mae']:7.4f} {'':>7} {ref['ttc_rms']:8.4f}", flush=True)
    for name in names:
        c = cfg.replace(fx=variant_formats(cfg, name))
        r = measure(FixedModel(c, forest))
        r["mae_rel"] = r["mae"] / ref["mae"] - 1
        r["ttc_rel"] = r["ttc_rms"] / ref["ttc_rms"] - 1
        r["every"] = every
        rows[name] = r
        path.write_text(json.dumps(rows, indent=1) + "\n")
        print(f"{name:<38} {r['mae']:7.4f} {r['mae_rel']:+7.2%} {r['ttc_rms']:8.4f} "
              f"{r['ttc_rel']:+7.2%}", flush=True)
    return rows
