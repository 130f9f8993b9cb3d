"""Tables and PNG figures of the evaluations (written beside their JSON)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .evaluate import PAPER, PATTERNS

__all__ = ["flow_table", "flow_plots", "ttc_table", "ttc_plots"]

_NAMES = {"horizontal": "Horizontal", "translation2d": "2D transl.", "rotation": "Rotation",
          "looming": "Looming", "global": "Global"}


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def flow_table(res: dict) -> str:
    cols = list(PATTERNS) + ["global"]
    lines = ["Table 1: average MAE (px/frame), this run vs the paper",
             f"{'method':<16}" + "".join(f"{_NAMES[c]:>12}" for c in cols)]
    for m, r in res["models"].items():
        lines.append(f"{m:<16}" + "".join(f"{r[c]['mae']:>12.3f}" for c in cols))
        ref = PAPER.get(m.split()[0]) or PAPER.get("forest" if "forest" in m else "voting")
        if ref:
            lines.append(f"{'  paper':<16}" + "".join(f"{ref[c]:>12.3f}" for c in cols))
    cov = {m: np.mean([lv["coverage"] for p in PATTERNS for lv in r[p]["levels"]])
           for m, r in res["models"].items()}
    lines.append("valid fraction of sampled pixels: "
                 + ", ".join(f"{m} {c:.3f}" for m, c in cov.items()))
    return "\n".join(lines)


def flow_plots(res: dict, out: Path) -> None:
    plt = _plt()
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4))
    for m, r in res["models"].items():
        lv = r["horizontal"]["levels"]
        ax.plot([x["level"] for x in lv], [x["mae"] for x in lv], "o-", ms=3, label=m)
    ax.set_xlabel("horizontal speed (px/frame)")
    ax.set_ylabel("MAE (px/frame)")
    ax.set_title("Figure 2: MAE vs speed, 1-D horizontal translation")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fig2_mae_vs_speed.png", dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(1, 3, figsize=(11, 3.6))
    for ax, p in zip(axes, PATTERNS[1:]):
        for i, (m, r) in enumerate(res["models"].items()):
            lv = r[p]["levels"]
            x = np.arange(len(lv)) + (i - 0.5) * 0.35
            ax.bar(x, [v["mae"] for v in lv], width=0.35, label=m)
        ax.set_xticks(range(len(lv)), [f"{v['level']:g}" for v in lv])
        ax.set_title(_NAMES[p])
        ax.set_xlabel("level")
        ax.grid(alpha=0.3, axis="y")
    axes[0].set_ylabel("MAE (px/frame)")
    axes[0].legend()
    fig.suptitle("Figure 3: MAE of 2-D motion patterns")
    fig.tight_layout()
    fig.savefig(out / "fig3_mae_patterns.png", dpi=120)
    plt.close(fig)


def ttc_table(res: dict) -> str:
    methods = list(res["pooled_rms"])
    seqs = res["sequences"]
    lines = ["Figure 4: RMS of global TTC vs ground truth (s); 'model' is the paper's mean of "
             "clamped per-pixel TTC (through the calibrated table when the forest has one), "
             "'mean div' the TTC of the mean divergence, 'paper's Eq. 5' the uncalibrated table",
             f"{'method':<28}" + "".join(f"{n:>11}" for n in seqs) + f"{'pooled':>11}"]
    for m in methods:
        lines.append(f"{m:<28}" + "".join(f"{r[m]['rms']:>11.3f}" for r in seqs.values())
                     + f"{res['pooled_rms'][m]:>11.3f}")
    lines.append(f"{'paper':<28}" + " " * 11 * len(seqs)
                 + f"{res['paper']['ttc_rms_synthetic']:>11.3f}")
    first = next(iter(seqs.values()))
    lines.append(f"frames with ground truth in range: "
                 f"{first['model']['n']}/{first['model']['n_range']} per sequence")
    if "real" in res:
        rl = res["real"]
        lines.append(f"real (NASA Coke can, {rl['fps']:g} fps assumed): slope "
                     f"{rl['slope_s_per_frame']:.4f} s/frame (constant approach: "
                     f"{rl['expected_slope']:.4f}), RMS about the constant-approach line "
                     f"{rl['rms_about_constant_approach']:.3f} s (paper, its own real "
                     f"sequence: {res['paper']['ttc_rms_real']:.3f} s)")
        md = rl["mean_div"]
        lines.append(f"  unclamped, from the mean divergence: TTC {np.nanmin(rl['est_mean_div']):.2f}"
                     f"..{np.nanmax(rl['est_mean_div']):.2f} s, slope "
                     f"{md['slope_s_per_frame']:.4f} s/frame, RMS about the constant-approach "
                     f"line {md['rms_about_constant_approach']:.3f} s")
    return "\n".join(lines)


def ttc_plots(res: dict, out: Path) -> None:
    plt = _plt()
    out.mkdir(parents=True, exist_ok=True)
    seqs = res["sequences"]
    fig, axes = plt.subplots(1, len(seqs) + ("real" in res), figsize=(4 * (len(seqs) + 1), 3.6))
    for ax, (name, r) in zip(axes, seqs.items()):
        fps = res["protocol"]["fps"]
        t = np.array(r["frames"]) / fps
        ax.plot(t, r["gt"], "k--", label="ground truth")
        for m, est in r["est"].items():
            ax.plot(t, est, label=f"{m} (RMS {r[m]['rms']:.3f} s)")
        ax.set_ylim(0, 5.5)
        ax.set_title(name)
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("global TTC (s)")
    if "real" in res:
        ax = axes[-1]
        rl = res["real"]
        ax.plot(rl["frames"], rl["est"], "o-", ms=3, label="model (clamped mean)")
        ax.plot(rl["frames"], rl["est_mean_div"], "s-", ms=3, label="from mean divergence")
        k = np.array(rl["frames"])
        ax.plot(k, rl["intercept"] + rl["slope_s_per_frame"] * k, "k:", label="linear fit")
        ax.set_title("NASA Coke can (real, 30 fps assumed)")
        ax.set_xlabel("frame")
        ax.set_ylim(0, max(5.5, np.nanmax(rl["est_mean_div"]) * 1.1))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Figure 4/5: global average TTC per frame")
    fig.tight_layout()
    fig.savefig(out / "fig4_ttc.png", dpi=120)
    plt.close(fig)
