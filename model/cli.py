"""``tauflow``: train, evaluate, benchmark, and run the model on users' frames."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .config import DEFAULT, PRESETS, Config
from .data import DataError
from .forest import Forest, ForestError, default_forest_path, load_default

__all__ = ["main"]


class UsageError(ValueError):
    pass


def _config(args) -> Config:
    cfg = PRESETS[getattr(args, "preset", None) or "default"]
    return _strided(args, cfg)


def _stride_arg(text: str) -> int:
    """``--stride``: an integer the configuration accepts (its rule: a power of two)."""
    try:
        return DEFAULT.replace(stride=int(text)).stride
    except ValueError:
        raise argparse.ArgumentTypeError(f"a power of two (1, 2, 4, ...), got {text!r}") from None


def _positive_int(text: str) -> int:
    """A whole number of at least 1."""
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1:
        raise argparse.ArgumentTypeError(f"a whole number of at least 1, got {text!r}")
    return v


def _noise_arg(kind: str, text: str) -> float:
    """``--noise`` / ``--flicker``: a number :func:`~.config.check_noise` accepts."""
    from .config import check_noise
    try:
        v = float(text)
        check_noise(**{kind: v})
    except ValueError:
        what = ("a number of grey levels, 0 or more" if kind == "sigma"
                else "a fraction in [0, 1), e.g. 0.05")
        raise argparse.ArgumentTypeError(f"{what}, got {text!r}") from None
    return v


def _strided(args, cfg: Config) -> Config:
    """``cfg`` on the probe grid ``--stride`` asks for, in the fixed-point order
    ``--gauss-first`` asks for (unchanged without them)."""
    s = getattr(args, "stride", None)
    cfg = cfg if s is None else cfg.replace(stride=s)
    if getattr(args, "gauss_first", False):
        cfg = cfg.replace(fx=cfg.fx.replace(gauss_first=True))
    return cfg


def _model(args, cfg: Config, method: str = "forest", kind: str | None = None):
    """The model the arguments ask for; ``kind`` ("float" / "fixed") overrides ``--model``."""
    from .fixed import FixedModel
    from .pipeline import FloatModel

    if method == "voting":
        return FloatModel(cfg, None, "voting")
    forest = Forest.load(args.forest) if getattr(args, "forest", None) else load_default(cfg)
    kind = kind or getattr(args, "model", "float")
    cls = FixedModel if kind == "fixed" else FloatModel
    return cls(_strided(args, forest.config), forest)


def _write_json(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=1, sort_keys=True) + "\n")


# --- train -----------------------------------------------------------------------------
def cmd_train(args) -> int:
    from .train import train_forest

    cfg = _config(args)
    if args.samples:
        cfg = cfg.replace(train_samples=args.samples)
    out = Path(args.out) if args.out else default_forest_path(cfg)
    t0 = time.time()
    forest = train_forest(cfg, seed=args.seed, jobs=args.jobs, progress=not args.quiet)
    forest.save(out)
    print(f"forest: {forest.n_trees} trees, splits max {forest.n_splits().max()}, "
          f"depth max {forest.depths().max()}, {forest.meta['n_samples']} samples, "
          f"{time.time() - t0:.0f} s -> {out}")
    return 0


# --- calibrate -------------------------------------------------------------------------
def cmd_calibrate(args) -> int:
    from .calibrate import calibrate
    from .data import validation_images
    from .pipeline import FloatModel

    cfg = _config(args)
    path = Path(args.forest) if args.forest else default_forest_path(cfg)
    forest = Forest.load(path)
    images = validation_images(args.images)
    res = calibrate(FloatModel(forest.config, forest), forest.config, images,
                    every=args.every, jobs=args.jobs, progress=not args.quiet)
    forest.meta["ttc_calibration"] = res
    forest.save(path)
    for m in ("model", "farneback", "dis"):
        r = res[m]
        print(f"{m:<10} a = {r['a']:.4f}, c = {r['c']:.4f}: global TTC RMS on the "
              f"{len(images)} validation sequences {r['rms_before']:.3f} s -> "
              f"{r['rms_after']:.3f} s ({r['frames']} frames)")
    print(f"stored in {path}")
    return 0


# --- eval ------------------------------------------------------------------------------
def cmd_eval(args) -> int:
    from . import evaluate, plots

    cfg = _config(args)
    out = Path(args.out)
    if args.what != "ttc" and args.noise:
        raise UsageError("--noise is for `tauflow eval ttc`")
    if args.what == "perpendicular":
        from .data import validation_images
        model = _model(args, cfg)
        res = evaluate.perpendicular_errors(model, model.cfg,
                                            dict(validation_images(args.images or 6)),
                                            jobs=args.jobs)
        _write_json(out / "perpendicular.json", res)
        print(f"horizontal channel, {args.images or 6} validation views: |vx_est - vx| "
              f"(bias) against the perpendicular speed vy")
        for vx in sorted({r["vx"] for r in res}):
            print(f"vx {vx:4.1f} | " + " | ".join(
                f"vy {r['vy']:3.1f}: {r['mae']:.3f} ({r['bias']:+.3f})"
                for r in res if r["vx"] == vx))
        return 0
    if args.what == "flow":
        models = {"forest": _model(args, cfg, kind="float"),
                  "forest (fixed)": _model(args, cfg, kind="fixed")}
        if cfg is DEFAULT and not args.forest:
            models["forest (paper preset)"] = _model(args, PRESETS["paper"])
        models["forest (paper preset)"] = models.pop("forest (paper preset)", None)
        models = {k: v for k, v in models.items() if v is not None}
        models["voting"] = _model(args, cfg, "voting")
        cfg = models["forest"].cfg
        images = evaluate.EVAL_IMAGES[: args.images] if args.images else evaluate.EVAL_IMAGES
        res = evaluate.evaluate_flow(models, cfg, images=images, jobs=args.jobs,
                                     progress=not args.quiet)
        res["paper"] = evaluate.PAPER
        _write_json(out / "flow.json", res)
        plots.flow_plots(res, out)
        print(plots.flow_table(res))
    elif args.noise:
        return _eval_ttc_noise(args, cfg, out)
    else:
        model = _model(args, cfg)
        cfg = model.cfg
        print(f"ttc eval: {args.model} model", file=sys.stderr)
        res = evaluate.evaluate_ttc(model, cfg, baselines=not args.no_baselines,
                                    jobs=args.jobs, frames_limit=args.frames,
                                    progress=not args.quiet)
        res["model_kind"] = args.model
        res["real"] = evaluate.evaluate_real(model, cfg)
        res["paper"] = {k: evaluate.PAPER[k] for k in ("ttc_rms_synthetic", "ttc_rms_real")}
        _write_json(out / "ttc.json", res)
        plots.ttc_plots(res, out)
        print(plots.ttc_table(res))
    return 0


def _eval_ttc_noise(args, cfg, out: Path) -> int:
    """Figure 4's pooled RMS on clean frames, with the flicker alone, and with each noise
    level alone and with the flicker (no OpenCV baselines); ``ttc_noise.json``."""
    from . import evaluate

    model = _model(args, cfg)
    cfg = model.cfg
    settings = [(0.0, 0.0)]
    if args.flicker:
        settings.append((0.0, args.flicker))
    for sigma in args.noise:
        settings.append((sigma, 0.0))
        if args.flicker:
            settings.append((sigma, args.flicker))
    rows = []
    for sigma, flicker in settings:
        res = evaluate.evaluate_ttc(model, cfg, baselines=False, jobs=args.jobs,
                                    frames_limit=args.frames, progress=not args.quiet,
                                    noise=sigma, flicker=flicker)
        rows.append({"noise": sigma, "flicker": flicker,
                     "pooled_rms": res["pooled_rms"]["model"],
                     "sequences": {n: r["model"]["rms"] for n, r in res["sequences"].items()}})
        r = rows[-1]
        print(f"noise sigma {sigma:g}, flicker +-{100 * flicker:g}%: pooled TTC RMS "
              f"{r['pooled_rms']:.3f} s ({r['pooled_rms'] / rows[0]['pooled_rms']:.2f}x "
              f"clean); " + ", ".join(f"{n} {v:.3f}" for n, v in r["sequences"].items()),
              flush=True)
    _write_json(out / "ttc_noise.json", {"model_kind": args.model, "rows": rows})
    return 0


# --- ablate ---------------------------------------------------------------------------
#: Each variant changes one choice of the default configuration.
ABLATIONS = {
    "default": {},
    "random forest (the paper's kind; the default until 2026-12-18)": {
        "forest_kind": "random", "min_samples_leaf": 5, "max_features": 1.0 / 3.0},
    "raw energies (paper)": {"feature": "raw"},
    "no opponent features": {"opponent": False},
    "square speed distribution (paper)": {"train_speeds": "square"},
    "half the training motions affine": {"train_affine": 0.5},
    "sigma_S = NS/6": {"sigma_s": DEFAULT.ns / 6},
    "sigma_S = NS (the print; the default until 2026-12-23)": {"sigma_s": None},
    "both channels to the trees": {"cross_channel": True},
    "clean training frames (the default until 2026-12-23)": {
        "train_noise": 0.0, "train_flicker": 0.0},
    "training frames with sensor noise up to sigma 6 (not 3)": {"train_noise": 6.0},
    "training frames with flicker, no noise": {"train_noise": 0.0},
}


def cmd_ablate(args) -> int:
    """Table 1 protocol on validation views of the training photographs, per variant."""
    from . import evaluate
    from .data import validation_images
    from .pipeline import FloatModel
    from .train import cached_training_set, fit

    val = dict(validation_images(args.images))
    val_ttc = validation_images(args.ttc_images)
    names = args.only or list(ABLATIONS)
    rows = {}
    for name in names:
        if name not in ABLATIONS:
            raise UsageError(f"unknown variant {name!r}; known: {', '.join(ABLATIONS)}")
        cfg = DEFAULT.replace(**ABLATIONS[name])
        X, y, _ = cached_training_set(cfg, 0, args.jobs, not args.quiet)
        forest, _ = fit(X, y, cfg, 0, args.jobs)
        models = {"forest": FloatModel(cfg, forest), "voting": FloatModel(cfg, None, "voting")}
        res = evaluate.evaluate_flow(models, cfg, jobs=args.jobs, progress=not args.quiet,
                                     arrays=val)
        rows[name] = {m: {p: r[p]["mae"] for p in list(evaluate.PATTERNS) + ["global"]}
                      for m, r in res["models"].items()}
        line = (f"{name:<36} forest {rows[name]['forest']['global']:.3f}  "
                f"voting {rows[name]['voting']['global']:.3f}")
        if args.ttc:
            rows[name]["ttc"] = _ablate_ttc(models["forest"], cfg, val_ttc, args)
            t = rows[name]["ttc"]
            line += (f"  TTC RMS {t['clean']:.3f} s, sigma {t['noise']:g} and flicker "
                     f"+-{100 * t['flicker']:g}% {t['noisy']:.3f} s ({t['ratio']:.2f}x)")
        print(line, flush=True)
        _write_json(Path(args.out) / "ablation.json", rows)  # after each: long runs
    return 0


def _ablate_ttc(model, cfg: Config, images, args) -> dict:
    """The calibration's protocol on validation looming sequences: the table fitted on
    the clean frames, its per-frame global TTC RMS there and, through the same table,
    with sensor noise and flicker (the robustness ``tauflow eval ttc --noise`` measures
    on the evaluation images)."""
    from . import calibrate

    clean = calibrate.collect(model, cfg, images, jobs=args.jobs, progress=not args.quiet,
                              baselines=False)["model"]
    cal, info = calibrate.fit(clean, cfg)
    noisy = calibrate.collect(model, cfg, images, jobs=args.jobs, progress=not args.quiet,
                              baselines=False, noise=args.noise,
                              flicker=args.flicker)["model"]
    out = {"clean": info["rms_after"], "noisy": calibrate.frame_rms(noisy, cal, cfg),
           "noise": args.noise, "flicker": args.flicker, "a": cal.a, "c": cal.c,
           "images": [n for n, _ in images]}
    out["ratio"] = out["noisy"] / out["clean"]
    return out


# --- bench ---------------------------------------------------------------------------
def _rate(results, n: int) -> tuple[float, float]:
    """(frames/s, seconds) over ``n`` results after the first (which fills the window)."""
    next(results)
    t0 = time.perf_counter()
    k = sum(1 for _, _ in zip(range(n), results))
    dt = time.perf_counter() - t0
    return k / dt, dt


def _rates_alternate(model, frames, n: int, jobs) -> tuple[float, float, float]:
    """(frames/s compiled, frames/s NumPy form, seconds) of ``n`` output frames after
    the first, both streams fed the same frames one after the other (each frame's two
    pushes back to back), so a shared machine's load falls on both alike."""
    nt = model.cfg.nt
    t = [0.0, 0.0]
    with model.stream(jobs, fast=True) as new, model.stream(jobs, fast=False) as old:
        for k, f in enumerate(frames[:nt + n]):
            for i, s in enumerate((new, old)):
                t0 = time.perf_counter()
                s.push(f)
                if k >= nt:
                    t[i] += time.perf_counter() - t0
    return n / t[0], n / t[1], t[0]


def cmd_bench(args) -> int:
    from .sequences import translation
    from .data import eval_image

    cfg = DEFAULT
    model = _model(args, cfg)
    n_ref = args.reference_frames or (2 if args.reference else 0)
    n = 0 if args.reference else args.frames
    frames = translation(eval_image("Army"), 2.0, 1.0, cfg.nt + max(n, n_ref)).frames
    size = f"{frames.shape[2]}x{frames.shape[1]}"
    line = f"{args.model} model:"
    if n and args.no_previous:
        rate, dt = _rate(model.run(frames, jobs=args.jobs), n)
        line += f" {rate:.3f} frames/s at {size} (streaming, steady state, {n} frames, {dt:.1f} s)"
    elif n:
        rate, prev, dt = _rates_alternate(model, frames, n, args.jobs)
        line += (f" {rate:.3f} frames/s at {size} (streaming, steady state, {n} frames, "
                 f"{dt:.1f} s); previous NumPy stream {prev:.3f} frames/s (same frames, "
                 f"alternately); {rate / prev:.2f}x")
    if n_ref:
        ref, dt = _rate(model.run_reference(frames), n_ref)
        line += (f"{';' if n else ''} reference (direct form) {ref:.3f} frames/s"
                 f"{'' if n else ' at ' + size} ({n_ref} frames, {dt:.1f} s)")
        if n:
            line += f"; {rate / ref:.1f}x"
    print(line)
    return 0


# --- flow / ttc on users' data ----------------------------------------------------------
def _run_user(args, kind: str) -> int:
    from . import io as tio
    from tqdm import tqdm

    cfg = _config(args)
    model = _model(args, cfg)
    cfg = model.cfg
    if kind == "ttc":
        cfg = cfg.replace(fps=args.fps)
        model.cfg = cfg
    frames = tio.read_frames(args.frames, min_frames=cfg.nt,
                             warn=lambda m: print(f"tauflow: warning: {m}", file=sys.stderr))
    out = Path(args.out)
    if out.suffix != ".npz":
        raise UsageError(f"--out must name a .npz file, got {out}")
    n_out = len(frames) - cfg.nt + 1
    rows = {k: [] for k in ("vx", "vy", "ttc", "valid", "frame")}
    overlay = []
    bar = tqdm(total=n_out, desc=kind, unit="frame", disable=args.quiet or args.json)
    for r in model.run(frames):
        rows["frame"].append(r.frame)
        if kind == "flow":
            valid = r.flow_valid
            rows["vx"].append(r.vx.astype(np.float32))
            rows["vy"].append(r.vy.astype(np.float32))
            vals = np.hypot(r.vx, r.vy)[valid]
        else:
            valid = r.div_valid
            rows["ttc"].append(r.ttc.astype(np.float32))
            from .ttc import global_ttc, heat_value
            vals = heat_value(r.ttc, cfg)[valid]
            if args.overlay:
                overlay.append(tio.overlay_frame(frames[r.frame], r.ttc, cfg.ttc_min,
                                                 cfg.ttc_max, global_ttc(r.ttc, cfg),
                                                 label=f"frame {r.frame}"))
        rows["valid"].append(valid)
        if args.json:
            print(json.dumps({"frame": r.frame, "valid_fraction": float(valid.mean()),
                              "mean": float(vals.mean()) if vals.size else None}), flush=True)
        bar.update(1)
    bar.close()
    arrays = {k: np.stack(v) for k, v in rows.items() if v}
    arrays["frame"] = np.asarray(rows["frame"], dtype=np.int64)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, **arrays)
    if kind == "ttc" and args.overlay:
        tio.write_overlay(args.overlay, overlay, args.fps)
    if not args.json and not args.quiet:
        print(f"{n_out} output frames -> {out}", file=sys.stderr)
    return 0


# --- fixed-point model: bounds, operation counts, node memory image, width sweep ---------
def cmd_fixed(args) -> int:
    from . import fixed

    cfg = _config(args)
    if args.what == "bounds":
        print(f"{'accumulator':<36} {'min':>16} {'max':>16} {'bits':>4}  output    saturates")
        for r in fixed.bounds(cfg):
            print(f"{r['stage']:<36} {r['lo']:>16} {r['hi']:>16} {r['bits']:>4}  "
                  f"{r['out']:<9} {'yes' if r['saturates'] else ''}")
        print(f"(all accumulators < 2**47: "
              f"{all(max(-r['lo'], r['hi']) < 2**47 for r in fixed.bounds(cfg))})")
    elif args.what == "ops":
        oc = fixed.op_counts(cfg)
        for form in ("direct", "used"):
            print(f"{form} form{'':<36} mult/pixel  add/pixel")
            for k, (m, a) in oc[form].items():
                print(f"  {k:<44} {m:>9} {a:>10}")
            m, a = oc[f"{form}_total"]
            print(f"  {'total':<44} {m:>9} {a:>10}")
        m = oc["used_total"][0]
        print(f"saving: {oc['direct_total'][0] / m:.2f}x fewer multiplications")
        print(f"tree compares per pixel (both channels, worst case): {oc['tree_compares']}")
        if oc["stride"] > 1:
            print(f"probe grid, stride {oc['stride']}{'':<22} mult/pixel  add/pixel "
                  "(per camera pixel)")
            for k, (gm, ga) in oc["grid"].items():
                print(f"  {k:<44} {gm:>9.1f} {ga:>10.1f}")
            gm, ga = oc["grid_total"]
            print(f"  {'total':<44} {gm:>9.1f} {ga:>10.1f}")
            print(f"saving: {m / gm:.2f}x fewer multiplications than stride 1; tree "
                  f"compares per camera pixel {oc['grid_tree_compares']:.0f}")
            m = gm
        if oc["gauss_first"]:
            ref = fixed.op_counts(cfg.replace(stride=1, fx=cfg.fx.replace(gauss_first=False)))
            r = ref["used_total"][0]
            print(f"Gauss first: {r / m:.2f}x fewer multiplications than the temporal-first "
                  f"order at stride 1 ({r})")
        for cpp, what in ((65, "320x240 at 30 fps, 150 MHz"), (10.8, "640x480 at 60 fps, 200 MHz"),
                          (7.2, "1280x720 at 30 fps, 200 MHz")):
            print(f"multipliers at {cpp} cycles/pixel ({what}): {int(-(-m // cpp))}")
    elif args.what == "image":
        from .nodemem import QuantForest, write_image

        forest = Forest.load(args.forest) if args.forest else load_default(cfg)
        folder = write_image(QuantForest.from_forest(forest, forest.config), args.out)
        meta = json.loads((folder / "forest.json").read_text())
        bits, depth, nodes = meta["word_bits"], meta["depth"], sum(meta["n_nodes"])
        print(f"node memory: {nodes:,} nodes of {bits} bits = {meta['bytes']:,.0f} bytes used "
              f"({meta['trees']} memories of {depth} words: "
              f"{meta['trees'] * depth * bits / 8:,.0f} bytes allocated) -> {folder}")
    else:
        from .widths import VARIANTS, run_sweep

        bad = [n for n in args.only or () if n not in VARIANTS]
        if bad:
            raise UsageError(f"unknown sweep variant {bad[0]!r}; known: {', '.join(VARIANTS)}")
        if args.validation is not None:
            from .widths import run_validation_sweep
            run_validation_sweep(cfg, Path(args.out), args.validation, args.only)
        else:
            run_sweep(cfg, Path(args.out), jobs=args.jobs, every=args.every,
                      only=args.only, progress=not args.quiet)
    return 0


class _Parser(argparse.ArgumentParser):
    """Argument errors as one line, ``tauflow: error: ...`` (exit 2), without the usage
    block (``--help`` has it)."""

    def error(self, message):
        self.exit(2, f"tauflow: error: {self.prog.split()[-1]}: {message}\n"
                  if " " in self.prog else f"tauflow: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="tauflow", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)

    def common(sp, jobs=True):
        sp.add_argument("--forest", help="forest file (default: the shipped one)")
        sp.add_argument("--preset", choices=tuple(PRESETS),
                        help="configuration and its shipped forest (default: default; "
                             "paper: raw energies, square speed distribution)")
        sp.add_argument("--quiet", action="store_true", help="no progress bar")
        sp.add_argument("--model", choices=("float", "fixed"), default="float",
                        help="float reference or the bit-accurate fixed-point model")
        sp.add_argument("--stride", type=_stride_arg,
                        help="probe grid: flow and TTC at every N-th pixel of every N-th "
                             "row (a power of two; default 1)")
        sp.add_argument("--gauss-first", action="store_true",
                        help="fixed-point model: each channel's spatial Gauss on the DoG "
                             "frame before the temporal filter (Formats.gauss_first)")
        if jobs:
            sp.add_argument("--jobs", type=int, default=2, help="worker processes")

    sp = sub.add_parser("train", help="train the forest on packaged natural photographs")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--samples", type=int, help="training samples (default: the paper's)")
    sp.add_argument("--out", help="forest file (default: the shipped one)")
    sp.add_argument("--preset", choices=tuple(PRESETS))
    sp.add_argument("--jobs", type=int, default=-1)
    sp.add_argument("--quiet", action="store_true")
    sp.set_defaults(func=cmd_train)

    sp = sub.add_parser("calibrate", help="fit the TTC table to the forest's divergence bias "
                                          "on validation looming sequences")
    sp.add_argument("--images", type=int, default=6, help="validation views")
    sp.add_argument("--every", type=int, default=3, help="every n-th output frame")
    common(sp)
    sp.set_defaults(func=cmd_calibrate)

    sp = sub.add_parser("eval", help="the paper's evaluations")
    sp.add_argument("what", choices=("flow", "ttc", "perpendicular"),
                    help="perpendicular: the horizontal channel's error against the "
                         "vertical speed, on validation views")
    sp.add_argument("--out", default="build/eval")
    sp.add_argument("--images", type=int, help="first N images only (flow); validation views (perpendicular, default 6)")
    sp.add_argument("--frames", type=int, help="first N frames of each sequence only (ttc)")
    sp.add_argument("--no-baselines", action="store_true", help="skip the OpenCV baselines")
    sp.add_argument("--noise", type=lambda t: _noise_arg("sigma", t), nargs="+", metavar="SIGMA",
                    help="ttc: Figure 4 again with Gaussian sensor noise of each SIGMA grey "
                         "levels (and with --flicker), pooled RMS against clean")
    sp.add_argument("--flicker", type=lambda t: _noise_arg("flicker", t), default=0.05,
                    help="with --noise: brightness flicker, +-fraction per frame "
                         "(default 0.05; 0: none)")
    common(sp)
    sp.set_defaults(func=cmd_eval)

    sp = sub.add_parser("ablate", help="design choices measured on validation images")
    sp.add_argument("--out", default="build/eval")
    sp.add_argument("--images", type=int, default=12, help="validation views")
    sp.add_argument("--only", nargs="+", help="variants to run (default: all)")
    sp.add_argument("--ttc", action="store_true",
                    help="also the TTC RMS on validation looming sequences, clean and with "
                         "--noise and --flicker, through a table fitted on the clean ones")
    sp.add_argument("--ttc-images", type=_positive_int, default=6, help="validation views (--ttc)")
    sp.add_argument("--noise", type=lambda t: _noise_arg("sigma", t), default=4.0,
                    metavar="SIGMA", help="--ttc: sensor noise sigma, grey levels (4)")
    sp.add_argument("--flicker", type=lambda t: _noise_arg("flicker", t), default=0.05,
                    help="--ttc: brightness flicker fraction (0.05)")
    sp.add_argument("--jobs", type=int, default=2)
    sp.add_argument("--quiet", action="store_true")
    sp.set_defaults(func=cmd_ablate)

    sp = sub.add_parser("fixed", help="fixed-point model: bounds, ops, node memory image, "
                                      "width sweep")
    sp.add_argument("what", choices=("bounds", "ops", "image", "sweep"))
    sp.add_argument("--out", default="build/fixed", help="image folder or sweep output")
    sp.add_argument("--every", type=int, default=4, help="sweep: every n-th TTC frame")
    sp.add_argument("--only", nargs="+", help="sweep: variants to run")
    sp.add_argument("--validation", type=_positive_int, metavar="VIEWS",
                    help="sweep: each variant's distance from the float flow on VIEWS "
                         "validation views (3 sequences each) instead of Table 1 and "
                         "Figure 4")
    common(sp)
    sp.set_defaults(func=cmd_fixed)

    sp = sub.add_parser("bench", help="frames per second of the model at 320x240, "
                                      "streaming and (same run) the previous NumPy stream")
    sp.add_argument("--frames", type=int, default=20, help="frames timed (streaming)")
    sp.add_argument("--reference-frames", type=int, default=0,
                    help="frames timed through the direct form too (run_reference)")
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--reference", action="store_true",
                   help="time the direct form only (2 frames unless --reference-frames)")
    g.add_argument("--no-previous", action="store_true",
                   help="skip the previous NumPy stream")
    sp.add_argument("--jobs", type=int, help="threads (default: up to 2)")
    common(sp, jobs=False)
    sp.set_defaults(func=cmd_bench)

    for kind in ("flow", "ttc"):
        sp = sub.add_parser(kind, help=f"{kind} of a frame sequence (images, folder, video)")
        sp.add_argument("frames", nargs="+", help="image files, one folder, or one video")
        sp.add_argument("--out", required=True, help="output .npz")
        sp.add_argument("--json", action="store_true", help="one summary line per frame")
        if kind == "ttc":
            sp.add_argument("--fps", type=float, default=DEFAULT.fps)
            sp.add_argument("--overlay", help="heat-map overlay: video file or PNG folder")
        common(sp, jobs=False)
        sp.set_defaults(func=lambda a, k=kind: _run_user(a, k))
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (DataError, ForestError, UsageError) as e:
        print(f"tauflow: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tauflow: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
