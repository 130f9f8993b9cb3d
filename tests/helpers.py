"""Test data, model expectations and timing oracles shared by several test files.

(``rtl_bench.py`` holds the stream benches; ``conftest.py`` the beat accounting.)  Test
files import from here, never from one another.

The whole pipeline and core (``test_rtl_pipeline.py``, ``test_rtl_core.py``,
``test_report.py``): :data:`QUICK`, :func:`small_forest`, :func:`frames_of`,
:func:`pixel_columns`, :func:`expected_results`.  The forest stage
(``test_rtl_forest.py``, ``test_rtl_forest_banks.py``): :data:`SETTINGS`,
:data:`STALL_CASES`, :func:`random_qforest`, :func:`random_features`,
:func:`small_set`, :func:`forest_cycles`.  Temporal codes (``test_rtl_spatial.py``,
``test_rtl_features.py``): :func:`random_temporal`, :func:`real_temporal`,
:func:`temporal_columns`.  Flow and divergence (``test_rtl_divergence.py``,
``test_rtl_ttc.py``): :func:`flow_config`, :func:`random_flow`, :func:`flow_set`,
:func:`div_set`.  The framer's rule (``test_rtl_framer.py``, ``test_rtl_core.py``):
:func:`mend`.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from tauflow.model import data, fixed, sequences, train
from tauflow.model.config import DEFAULT, Fmt, small_config
from tauflow.model.fixed import FixedModel
from tauflow.model.fixedpoint import saturate
from tauflow.model.nodemem import QuantForest
from tauflow.rtl.core import out_layout
from tauflow.rtl.framer import FrameError
from tauflow.rtl.pipeline import Build
from tauflow.sim.stalls import STALLS

from conftest import record_beats, record_count
from rtl_bench import REGRESS_ONLY

__all__ = ["QUICK", "small_forest", "image", "frames_of", "pixel_columns",
           "expected_results", "SETTINGS", "SETTING_IDS", "STALL_CASES", "random_qforest",
           "random_features", "small_set", "forest_cycles", "random_temporal",
           "real_temporal", "temporal_columns", "flow_config", "random_flow", "flow_set",
           "div_set", "mend", "pack", "got_beats", "check_tainted"]


# --- the pipeline and the core -------------------------------------------------------

#: A quick build of the small configuration (the default build's banks are sized for
#: the full one and would leave the small one at tens of cycles per pixel).  Its
#: spatial stage is the folded one, as the default build's (``ns`` = 9 <= 10 cycles).
QUICK = Build(name="quick", temporal_mults=4, spatial_cycles=10, feature_cycles=4, walkers=2,
              frame_store="onchip")


_CORES: dict = {}


def core(forest, cfg, w: int, h: int, build: Build):
    """``Core.from_forest(forest, cfg=cfg, width=w, height=h, build=build)``, one object
    per worker process for the same arguments (the same ``forest`` object): its Verilog
    is then generated once (:func:`tauflow.sim.runner.verilog`) for all the tests that
    build, lint or simulate it."""
    from tauflow.rtl.core import Core
    key = (id(forest), cfg, w, h, build)
    if key not in _CORES:
        _CORES[key] = (forest, Core.from_forest(forest, cfg=cfg, width=w, height=h,
                                                build=build))
    return _CORES[key][1]


def small_forest():
    """``(cfg, forest)``: :func:`tauflow.model.train.small_forest` and its configuration."""
    forest = train.small_forest()
    return forest.config, forest


def image():
    return data.validation_images(1)[0][1]


def frames_of(kind: str, cfg, n: int, h: int, w: int, factor: int = 1) -> np.ndarray:
    """``n`` frames of ``h * factor`` x ``w * factor`` pixels: the middle crop of a
    validation image looming (``kind`` ``"looming"``) or translating."""
    img = image()
    if kind == "looming":
        seq = sequences.looming(img, 0.03, n)
    else:
        seq = sequences.translation(img, 0.8, -0.4, n)
    H, W = h * factor, w * factor
    y0, x0 = (img.shape[0] - H) // 2, (img.shape[1] - W) // 2
    return seq.frames[:, y0:y0 + H, x0:x0 + W]


def pixel_columns(frames: np.ndarray) -> dict:
    """Raster-order ``pixel_layout`` columns of ``(n, H, W)`` frames."""
    n, h, w = frames.shape
    yy, xx = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    sof = np.tile(((yy == 0) & (xx == 0)).ravel(), n)
    eol = np.tile((xx == w - 1).ravel(), n)
    return {"pixel": frames.reshape(-1).astype(np.int64), "sof": sof.astype(np.int64),
            "eol": eol.astype(np.int64)}


def expected_results(cfg, forest, frames: np.ndarray,
                     debug: bool) -> tuple[dict, FixedModel]:
    """Per-beat results the core must give for ``frames`` (core-size frames), and the
    model: ``ttc``, ``valid`` (and with ``debug`` ``vx``, ``vy``, ``div_s``) per beat,
    ``known``: the beats from the first whole window on.  At ``cfg.stride`` s the
    results are the probe grid's: ``ceil(h / s) x ceil(w / s)`` a frame."""
    n, h, w = frames.shape
    h, w = cfg.grid_shape(h, w)
    inv = fixed.INVALID(cfg)
    ttc = np.full((n, h, w), inv, np.int64)
    cols = {}
    if debug:
        cols = {k: np.zeros((n, h, w), np.int64) for k in ("vx", "vy", "div_s")}
    model = FixedModel(cfg, forest)
    for res in model.run(frames):
        ttc[res.frame] = res.codes["ttc"]
        for k in cols:
            cols[k][res.frame] = res.codes[k]
    out = {"ttc": ttc.ravel(), "valid": (ttc != inv).ravel().astype(np.int64)}
    out |= {k: v.ravel() for k, v in cols.items()}
    out["known"] = np.repeat(np.arange(n) >= cfg.nt - 1, h * w)
    return out, model


# --- the forest stage ----------------------------------------------------------------

#: Build settings ``(walkers, lanes)`` under test: one lane with one or two walkers,
#: three lanes of one walker (two lanes share a memory copy, the third has its own) and
#: the fast build's three lanes of two walkers (three copies).
SETTINGS = [(1, 1), (2, 1), (1, 3), (2, 3)]
SETTING_IDS = [f"w{w}-l{n}" for w, n in SETTINGS]

#: ``(stall_in, stall_out)`` of the forest benches: each pattern on both sides.
STALL_CASES = [pytest.param(s, s, marks=pytest.mark.slow) if s in REGRESS_ONLY else (s, s)
               for s in STALLS]


def random_qforest(cfg, rng, *, leaf_range=None) -> QuantForest:
    """``cfg.n_trees`` random valid trees (preorder, at most ``cfg.max_depth`` deep and
    ``cfg.max_splits`` splits), thresholds from :func:`random_features`' distribution."""
    fx = cfg.fx
    lo, hi = leaf_range or (fx.leaf.min, fx.leaf.max)
    size = 2 * cfg.max_splits + 1
    T = cfg.n_trees
    feature = np.full((T, size), -1, np.int64)
    thr, left, right, leaf = (np.zeros((T, size), np.int64) for _ in range(4))
    n_nodes = np.zeros(T, np.int64)
    for t in range(T):
        count = [0, 0]                         # nodes, splits

        def grow(depth):
            i = count[0]
            count[0] += 1
            if depth < cfg.max_depth and count[1] < cfg.max_splits and rng.random() < 0.8:
                count[1] += 1
                feature[t, i] = rng.integers(cfg.n_inputs)
                thr[t, i] = _values(rng, cfg, 1)[0]
                left[t, i] = grow(depth + 1)
                right[t, i] = grow(depth + 1)
            else:
                leaf[t, i] = rng.integers(lo, hi + 1)
            return i

        grow(0)
        n_nodes[t] = count[0]
    return QuantForest(feature, thr, left, right, leaf, n_nodes, cfg)


def _values(rng, cfg, n):
    f = cfg.fx.feature
    v = rng.normal(0, 3000, n).astype(np.int64)
    ext = rng.random(n)
    v = np.where(ext < 0.02, f.min, np.where(ext > 0.98, f.max, v))
    return saturate(v, f)


def random_features(cfg, qf, rng, n):
    """Feature codes ``(n, n_inputs)``; one in four equal to a threshold of the forest
    (the ``<=`` edge)."""
    x = _values(rng, cfg, n * cfg.n_inputs).reshape(n, cfg.n_inputs)
    thresholds = qf.threshold[qf.feature >= 0]
    pick = rng.random(x.shape) < 0.25
    x[pick] = rng.choice(thresholds, pick.sum())
    return x


@lru_cache(maxsize=1)
def small_set():
    """``(cfg, qforest, fx, fy, okx, oky)``: random trees of the small configuration and
    600 random feature vectors per channel, with their ``ok`` flags."""
    cfg = small_config()
    rng = np.random.default_rng(2019)
    qf = random_qforest(cfg, rng)
    n = 600
    fx, fy = random_features(cfg, qf, rng, n), random_features(cfg, qf, rng, n)
    okx, oky = rng.random(n) < 0.8, rng.random(n) < 0.8
    return cfg, qf, fx, fy, okx, oky


def _walk_cycles(depth_x, depth_y, walkers: int):
    """Cycles a lane walks for each pixel: ``(2 dx + 3) + (2 dy + 3)`` (one walker) or
    ``2 max(dx, dy) + 3`` (two), ``dx``, ``dy`` the slowest tree's split nodes."""
    dx = np.max(np.asarray(depth_x), axis=0)
    dy = np.max(np.asarray(depth_y), axis=0)
    if walkers == 1:
        return (2 * dx + 3) + (2 * dy + 3)
    return 2 * np.maximum(dx, dy) + 3


def forest_cycles(depth_x, depth_y, walkers: int = 1, lanes: int = 1):
    """The timing oracle of :class:`tauflow.rtl.forest.Forest`: cycles the stage spends
    on each pixel and its latency, without stalls, given the split nodes each tree
    visits for the pixels' x and y features (arrays ``(n_trees, n)``, as
    ``QuantForest.traverse`` returns): ``(interval, latency)``, each ``(n,)``.

    ``interval[k]``: cycles from the input transfer of pixel ``k`` to that of pixel
    ``k + 1`` (the last one: to the transfer a further pixel would get); ``latency[k]``:
    from the input transfer of pixel ``k`` to its output transfer.  The schedule of
    :class:`~tauflow.rtl.forest.Forest`: pixel ``k`` goes to lane ``k mod lanes`` and
    walks there for ``T`` cycles (one walker per pixel: ``T = Tx + Ty``, ``Tx = 2 (max
    over trees of depth_x) + 3``, ``Ty`` likewise; two: ``T = 2 (max over trees and
    channels) + 3``: the root's fetch and read register, then two cycles a level).  The lane holds the sums ``T`` cycles after the transfer, or as
    soon as its result register has passed on the lane's previous pixel; it takes its
    next pixel one cycle later.  Results leave in input order, one per cycle at most,
    through one output register.  With one lane: interval ``T + 1``, latency ``T + 2``.
    """
    t = _walk_cycles(depth_x, depth_y, walkers)
    n = len(t)
    accept = np.zeros(n + 1, np.int64)    # input transfer (n: a further pixel)
    done = np.zeros(n, np.int64)          # cycle the lane loads its result register
    take = np.zeros(n, np.int64)          # cycle the output register loads the result
    for k in range(n + 1):
        a = 0 if k == 0 else accept[k - 1] + 1
        if k >= lanes:
            a = max(a, done[k - lanes] + 1)
        accept[k] = a
        if k == n:
            break
        e = a + int(t[k])
        if k >= lanes:
            e = max(e, take[k - lanes])
        done[k] = e
        take[k] = e + 1 if k == 0 else max(e + 1, take[k - 1] + 1)
    return np.diff(accept), take + 1 - accept[:n]


# --- temporal codes ------------------------------------------------------------------


def random_temporal(cfg, n: int, h: int, w: int, seed: int):
    """``(re, im)`` of shape ``(n, F, H, W)``: uniform codes over the whole temporal
    range, ``im[:, 0] = 0``; a block of each frame at the format's extremes (the Gabor
    sums saturate there)."""
    rng = np.random.default_rng(seed)
    t = cfg.fx.temporal
    F = len(cfg.ft_pos)
    re = rng.integers(t.min, t.max + 1, size=(n, F, h, w))
    im = rng.integers(t.min, t.max + 1, size=(n, F, h, w))
    hb, wb = max(1, h // 2), max(1, w // 2)
    sign = np.where((np.arange(wb) // 2) % 2 == 0, t.max, t.min)
    re[0, :, :hb, :wb] = sign
    im[0, :, :hb, :wb] = -sign - 1
    if n > 1:
        re[1, :, hb:, wb:] = t.max
        im[1, :, hb:, wb:] = t.min
    im[:, 0] = 0
    return re, im


def real_temporal(cfg, n: int, h: int, w: int, image: str = "Grove"):
    """Temporal codes of ``n`` consecutive windows of a Middlebury image translating by
    (1.5, -0.7) pixels/frame, each the middle ``h`` x ``w`` crop."""
    img = data.eval_image(image)
    seq = sequences.translation(img, 1.5, -0.7, cfg.nt + n - 1)
    y0, x0 = (img.shape[0] - h) // 2, (img.shape[1] - w) // 2
    dogs = fixed.dog(seq.frames[:, y0:y0 + h, x0:x0 + w], cfg)
    out = [fixed.temporal(dogs[k:k + cfg.nt], cfg) for k in range(n)]
    return np.stack([o[0] for o in out]), np.stack([o[1] for o in out])


def temporal_columns(re, im):
    """Raster-order input columns (``temporal_layout``) of ``(n, F, H, W)`` codes."""
    n, F, h, w = re.shape
    yy, xx = np.mgrid[0:h, 0:w]
    return {"re": re.transpose(0, 2, 3, 1).reshape(-1, F),
            "im": im.transpose(0, 2, 3, 1).reshape(-1, F),
            "full": np.ones(n * h * w, np.int64),
            "sof": np.tile(((yy == 0) & (xx == 0)).ravel(), n).astype(np.int64),
            "eol": np.tile((xx == w - 1).ravel(), n).astype(np.int64)}


# --- flow and divergence -------------------------------------------------------------


def flow_config(cfg, bits: int):
    """``cfg`` with ``fx.flow`` and ``fx.leaf`` ``bits`` wide (same fractional bits)."""
    fx = cfg.fx
    return cfg.replace(fx=fx.replace(flow=Fmt(bits, fx.flow.frac),
                                     leaf=Fmt(bits, fx.leaf.frac)))


def random_flow(cfg, shape, seed: int, p_valid: float = 0.85):
    """Random flow codes (full range, and a smooth expanding field) with random
    validity: ``(vx, vy, ok_x, ok_y)``, each ``shape``."""
    rng = np.random.default_rng(seed)
    fmt = cfg.fx.flow
    n, h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    vx = rng.integers(fmt.min, fmt.max + 1, size=shape)
    vy = rng.integers(fmt.min, fmt.max + 1, size=shape)
    if n > 1:      # frame 1: a looming field (positive divergence) with small noise
        vx[1] = np.clip((xx - w / 2) * 9 + rng.integers(-20, 21, (h, w)), fmt.min, fmt.max)
        vy[1] = np.clip((yy - h / 2) * 9 + rng.integers(-20, 21, (h, w)), fmt.min, fmt.max)
    ok_x = rng.random(shape) < p_valid
    ok_y = rng.random(shape) < p_valid
    return vx, vy, ok_x, ok_y


@lru_cache(maxsize=8)
def flow_set(h: int, w: int, flow_bits: int = DEFAULT.fx.flow.width):
    """Two frames of flow codes ``(vx, vy, ok_x, ok_y)``, each ``(2, h, w)``: the fixed
    model's flow (shipped default forest, leaves and flow ``flow_bits`` wide) of a
    looming Middlebury sequence, cropped at the centre, with 3 % of the validity bits
    cleared; then random codes with random validity (85 %)."""
    from tauflow.model.forest import load_default
    base = flow_config(DEFAULT, flow_bits)
    # The flow does not depend on the TTC table's calibration; leave it out.
    cfg = base.replace(ttc_calibrated=False) if hasattr(base, "ttc_calibrated") else base
    fm = fixed.FixedModel(cfg, load_default(DEFAULT))
    img = data.eval_image(data.EVAL_IMAGES[3])
    seq = sequences.looming(img, 0.01, cfg.nt)
    y0, x0 = (img.shape[0] - h) // 2, (img.shape[1] - w) // 2
    vx, vy, ox, oy = fm.flow_codes(fixed.dog(seq.frames, cfg), np.arange(y0, y0 + h),
                                   np.arange(x0, x0 + w))
    rng = np.random.default_rng(12)
    ox, oy = ox & (rng.random((h, w)) > 0.03), oy & (rng.random((h, w)) > 0.03)
    rvx, rvy, rox, roy = random_flow(cfg, (1, h, w), seed=13)
    return tuple(np.stack([a, b[0]]) for a, b in
                 ((vx, rvx), (vy, rvy), (ox, rox), (oy, roy)))


def div_set(h: int, w: int, flow_bits: int = DEFAULT.fx.flow.width):
    """``(div2, ok)``, each ``(2, h, w)``: the model's divergence of :func:`flow_set`."""
    vx, vy, ox, oy = flow_set(h, w, flow_bits)
    div2, ok = map(np.stack, zip(*(fixed.divergence(vx[f], vy[f], ox[f], oy[f])
                                   for f in range(2))))
    return div2, ok


# --- the framer ----------------------------------------------------------------------


def mend(packets, w: int, h: int):
    """Reference of the framer's mending rule for ``w`` x ``h`` frames: ``(frames,
    errors)``, ``frames`` a list of ``(h, w)`` arrays, ``errors`` the list of
    :class:`~tauflow.rtl.framer.FrameError` kinds in order.  A packet is ``(pixels,
    sof)``: one ``tlast``-terminated line."""
    frames, errors = [], []
    cur, y = None, 0
    for pixels, sof in packets:
        if sof:
            if cur is not None:
                errors.append(FrameError.EARLY_SOF)
                frames.append(cur)
            cur, y = np.zeros((h, w), np.int64), 0
        elif cur is None:
            errors.extend([FrameError.STRAY] * len(pixels))
            continue
        n = len(pixels)
        cur[y, :min(n, w)] = pixels[:w]
        if n < w:
            errors.append(FrameError.SHORT_LINE)
        elif n > w:
            errors.append(FrameError.LONG_LINE)
        y += 1
        if y == h:
            frames.append(cur)
            cur = None
    assert cur is None, "cases end with a whole frame"
    return frames, errors


def pack(cfg, debug: bool, want: dict) -> np.ndarray:
    """Expected ``tdata`` of every result beat."""
    lay = out_layout(cfg, debug)
    v = np.zeros(len(want["ttc"]), dtype=object)
    for name, f in lay:
        if name == "pad":
            continue
        col = np.asarray(want[name], dtype=np.int64)
        if name in ("vx", "vy", "div_s"):
            col = np.where(want["known"], col, 0)
        mask = (1 << f.width) - 1
        v = v + ((col.astype(object) & mask) << f.offset)
    return v


def got_beats(cfg, build, res, want) -> np.ndarray:
    """The result beats of ``res``, masked like :func:`pack`'s (the flow before the
    first whole window is don't-care)."""
    got = np.array([int(x, 16) for x in res["beats"]], dtype=object)
    if build.debug:
        lay = out_layout(cfg, True)
        for name in ("vx", "vy", "div_s"):
            f = lay[name]
            mask = ((1 << f.width) - 1) << f.offset
            got = np.where(want["known"], got, got & ~mask)
    return got


def check_tainted(cfg, build, res, want, shape, bad, hits) -> tuple[list[int], int]:
    """Check a Verilator-testbench run (:class:`~tauflow.sim.runner.CoreRun` ``res``) of
    mended frames with malformed frames ``bad`` (their indices) and memory errors
    ``hits`` (its ``fault_hits``) against the model's results ``want``: one result frame
    per frame begun, framed; every result the model's or INVALID; every frame whose
    window holds no malformed frame and no faulty word the model's exactly; some results
    the model has valid INVALID (the rules were exercised) and valid results again after
    a tainted frame.  Tainted: a malformed frame ``b``'s ``b .. b + nt - 1``; for an
    error while input frame ``f`` was the newest begun, ``f - 1 .. f + nt`` (the result
    frame then leaving, to the bus-error test's rule with a frame's margin).  Returns
    ``(clean frames, results INVALID where the model's are valid)``."""
    h, w = shape
    n = len(want["ttc"]) // (h * w)
    record_count(len(res.tdata), n * h * w)
    assert len(res.tdata) == n * h * w
    k = np.arange(n * h * w)
    assert np.array_equal(res.tuser, (k % (h * w) == 0).astype(np.uint8))
    assert np.array_equal(res.tlast, (k % w == w - 1).astype(np.uint8))
    exp = pack(cfg, True, want)
    got = got_beats(cfg, build, {"beats": [f"{int(v):x}" for v in res.tdata]}, want)
    invalid = fixed.INVALID(cfg)
    codes = np.array([int(v) & 0xFF for v in got])
    assert ((codes == invalid) | (got == exp)).all(), "a result neither the model's nor INVALID"
    in_sof = np.array(res.figures["in_sof"])
    tainted = set()
    for b in bad:
        tainted |= set(range(b, b + cfg.nt))
    for x in hits:
        f = int(np.searchsorted(in_sof, x["cycle"], side="right")) - 1
        tainted |= set(range(f - 1, f + cfg.nt + 1))
    got, exp, codes = got.reshape(n, -1), exp.reshape(n, -1), codes.reshape(n, -1)
    clean = [j for j in range(cfg.nt - 1, n) if j not in tainted]
    for j in clean:
        assert np.array_equal(got[j], exp[j]), (f"frame {j}: no malformed frame or faulty "
                                                f"word in its window, yet it differs")
    record_beats(len(clean) * h * w)
    lost = sum(int(((codes[j] == invalid) & (exp[j] & 0xFF != invalid)).sum())
               for j in sorted(tainted) if 0 <= j < n)
    assert lost > 0, "no result the model has valid came out INVALID"
    assert any(j - 1 in tainted and (exp[j] & 0xFF != invalid).any() for j in clean), \
        "no valid results after a tainted frame"
    return clean, lost
