"""Bit-width sweep of the fixed-point model: ``tauflow fixed sweep``.

Each variant narrows (or widens) one group of formats of the default
:class:`~tauflow.model.config.Formats` and measures, against the float model on the
same run: the global MAE of the Table 1 protocol (12 Middlebury images) and the pooled
TTC RMS of Figure 4 (every ``every``-th output frame).  The chosen default is the
narrowest setting of each group that stays within 2% (relative) of the float model.
"""

from __future__ import annotations

import json
from pathlib import Path

from .config import Config, Fmt

__all__ = ["VARIANTS", "variant_formats", "run_sweep"]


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
}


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
