"""The bit-accurate fixed-point model: each rule, the bounds, the node memory, and the
agreement with the float model."""

import math
from fractions import Fraction

import numpy as np
import pytest

from tauflow.model import data, fixed, sequences
from tauflow.model.config import DEFAULT, Fmt, small_config
from tauflow.model.fixedpoint import (csd_reciprocal, csd_value, log2_fixed, quantize,
                                      quantize_symmetric, round_shift, saturate, shift_add)
from tauflow.model.forest import load_default
from tauflow.model.nodemem import (QuantForest, feature_scale, node_word_bits, preorder,
                                   read_image, write_image)
from tauflow.model.pipeline import FloatModel


# --- rounding and saturation ------------------------------------------------------------
def test_round_shift_is_round_half_up():
    rng = np.random.default_rng(1)
    x = rng.integers(-2**40, 2**40, 5000)
    for s in (1, 3, 17):
        want = [math.floor(Fraction(int(v), 2**s) + Fraction(1, 2)) for v in x]
        assert round_shift(x, s).tolist() == want
    assert round_shift(np.array([5, -5, 6, -6, 7, -7]), 1).tolist() == [3, -2, 3, -3, 4, -3]
    assert round_shift(np.array([3, -3]), 0).tolist() == [3, -3]
    assert round_shift(np.array([3, -3]), -2).tolist() == [12, -12]


def test_saturate_clamps_and_never_wraps():
    f = Fmt(8, 2)
    x = np.array([-1000, -129, -128, 0, 127, 128, 1000])
    assert saturate(x, f).tolist() == [-128, -128, -128, 0, 127, 127, 127]
    u = Fmt(8, 0, False)
    assert saturate(np.array([-3, 0, 255, 256]), u).tolist() == [0, 0, 255, 255]
    assert quantize(np.array([0.125, -0.125, 100.0]), Fmt(8, 3)).tolist() == [1, -1, 127]


def test_quantised_taps_are_exactly_symmetric_and_unit_gain():
    tp = fixed.taps(DEFAULT)
    for q in (tp.dog1, tp.dog2, tp.gauss, *tp.temporal_re, *tp.gabor_re):
        assert np.array_equal(q, q[::-1])
    for q in (*tp.temporal_im, *tp.gabor_im):
        assert np.array_equal(q, -q[::-1]) and q[len(q) // 2] == 0
    fx = DEFAULT.fx
    assert tp.dog1.sum() == tp.dog2.sum() == 1 << fx.dog_coef.frac
    assert tp.gauss.sum() == 1 << fx.spatial_coef.frac
    with pytest.raises(ValueError):
        quantize_symmetric(np.array([0.01, 0.98, 0.01]), Fmt(6, 5), unit_sum=True)


def test_dog_of_a_flat_image_is_exactly_zero():
    """Unit-sum Gaussians cancel exactly away from the zero-padded border."""
    d = fixed.dog(np.full((100, 100), 173, np.uint8), DEFAULT)
    r = DEFAULT.dog_size
    assert (d[r:-r, r:-r] == 0).all() and (d != 0).any()


# --- log2, shift-add, tables -------------------------------------------------------------
def test_log2_fixed_accuracy_and_monotonicity():
    k, f = 10, 12
    x = np.unique(np.random.default_rng(2).integers(1, 2**45, 20000))
    got = log2_fixed(x, k, f) / 2.0**f
    # Truncating the mantissa to k bits underestimates by < log2(1 + 2**-k); the table
    # rounds by half an LSB.
    err = got - np.log2(x)
    assert err.max() <= 2.0**-f / 2 + 1e-12
    assert err.min() >= -(math.log2(1 + 2.0**-k) + 2.0**-f / 2) - 1e-12
    assert (np.diff(log2_fixed(np.arange(1, 5000), k, f)) >= 0).all()
    p = 2 ** np.arange(40)
    assert np.array_equal(log2_fixed(p, k, f), np.arange(40) << f)
    assert log2_fixed(np.array([0]), k, f)[0] == 0


def test_shift_add_divide_by_20_is_the_papers_then_refined():
    assert csd_reciprocal(20, 0.02) == [(1, 4), (-1, 6), (1, 8)]
    assert abs(csd_value([(1, 4), (-1, 6), (1, 8)]) * 20 - 1) == pytest.approx(0.015625)
    terms = fixed.average_terms(DEFAULT)
    assert abs(csd_value(terms) * 20 - 1) <= DEFAULT.fx.avg_max_error
    a = np.arange(-40960, 40961)
    got = shift_add(a, terms)
    assert np.abs(got - a / 20).max() <= 0.5 + 40960 * DEFAULT.fx.avg_max_error / 20


@pytest.mark.parametrize("m", [1, 2, 3, 7, 16, 20, 31, 64])
def test_shift_add_any_tree_count(m):
    terms = csd_reciprocal(m, 2**-9)
    assert abs(csd_value(terms) * m - 1) <= 2**-9
    a = np.arange(-5000, 5000)
    assert np.abs(shift_add(a, terms) - a / m).max() <= 0.5 + 5000 * 2**-9 / m


def test_reciprocal_table():
    first, r = fixed.recip_table(DEFAULT)
    n = DEFAULT.smooth**2
    assert first == n - DEFAULT.max_invalid == 1681 - 420
    counts = np.arange(first, n + 1)
    assert np.abs(r * counts / 2.0**DEFAULT.fx.recip_frac - 1).max() < 2.0**-17
    assert r.max() < 2**17  # fits a DSP48E1 B port (18 bits, signed)


def test_ttc_lookup_table():
    cfg = DEFAULT
    table = cfg.ttc_table
    assert len(table) == 46 and table[0] == 0.5 and table[-1] == pytest.approx(5.0)
    b = fixed.ttc_boundaries(cfg)
    assert (np.diff(b) < 0).all()
    scale = 2.0**cfg.fx.div.frac
    # Divergences of the table's own entries map to those entries.
    d = np.floor(2.0 / (table * cfg.fps + cfg.latency) * scale).astype(np.int64)
    codes = fixed.ttc_codes(d, np.ones_like(d, bool), cfg)
    assert codes.tolist() == list(range(46))
    # Random divergences: the nearest entry of the float TTC (clamped below at 0.5).
    rng = np.random.default_rng(3)
    d = rng.integers(1, int(0.2 * scale), 20000)
    t = (2.0 / (d / scale) - cfg.latency) / cfg.fps
    codes = fixed.ttc_codes(d, np.ones_like(d, bool), cfg)
    near = np.clip(np.round((t - cfg.ttc_min) / cfg.ttc_step), 0, None)
    inside = t < cfg.ttc_max + cfg.ttc_step / 2 - 1e-3
    far_from_edge = np.abs((t - cfg.ttc_min) / cfg.ttc_step % 1 - 0.5) > 1e-3
    sel = inside & far_from_edge
    assert np.array_equal(codes[sel], near[sel])
    assert (codes[~inside & far_from_edge] == fixed.NO_COLLISION(cfg)).all()
    special = fixed.ttc_codes(np.array([0, -5, 100]), np.array([True, True, False]), cfg)
    assert special.tolist() == [fixed.NO_COLLISION(cfg)] * 2 + [fixed.INVALID(cfg)]
    sec = fixed.ttc_from_code(special, cfg)
    assert np.isinf(sec[0]) and np.isnan(sec[2])


# --- bounds ----------------------------------------------------------------------------
_GAUSS_FIRST = small_config().replace(fx=small_config().fx.replace(gauss_first=True))


@pytest.mark.parametrize("cfg", [DEFAULT, small_config(), _GAUSS_FIRST],
                         ids=["default", "small", "small-gauss-first"])
def test_interval_analysis_bounds_every_accumulator(cfg):
    rows = fixed.bounds(cfg)
    assert len(rows) >= 14
    for r in rows:
        assert r["lo"] <= 0 <= r["hi"]
        assert max(-r["lo"], r["hi"]) < 2**47, r  # a DSP48E1 accumulator, and exact in float64
    # The vertical DoG bound is attained by a white frame: the analysis is tight there.
    by = {r["stage"]: r for r in rows}
    tp = fixed.taps(cfg)
    assert by["dog vertical g1"]["hi"] == 255 * int(tp.dog1.sum())


@pytest.mark.parametrize("cfg", [small_config(), _GAUSS_FIRST], ids=["small", "gauss-first"])
def test_bounds_hold_on_extreme_frames(cfg):
    """Every accumulator met on full-swing patterns (checkerboards, edges, binary noise,
    flicker) lies inside the interval analysis's range; the analysis is not vacuous.
    Gauss first (``Formats.gauss_first``) its own stages: the Gauss of the DoG, no
    Gauss of the temporal outputs."""
    h, w = 40, 48
    yy, xx = np.mgrid[:h, :w]
    rng = np.random.default_rng(4)
    patterns = [
        np.stack([((xx + yy + k) % 2) * 255 for k in range(cfg.nt)]),
        np.stack([((xx // 2 + k) % 2) * 255 for k in range(cfg.nt)]),
        rng.integers(0, 2, (cfg.nt, h, w)) * 255,
        np.where(xx < w // 2, 0, 255)[None].repeat(cfg.nt, 0),
        np.stack([np.full((h, w), 255 * (k % 2)) for k in range(cfg.nt)]),
    ]
    by = {r["stage"]: r for r in fixed.bounds(cfg)}
    seen = {}
    for fr in patterns:
        d = fixed.dog(fr.astype(np.uint8), cfg, trace=seen)
        if cfg.fx.gauss_first:
            fixed.gauss_first_energy(d, cfg, trace=seen)
        else:
            re, im = fixed.temporal(d, cfg, trace=seen)
            fixed.spatial_energy(re, im, cfg, trace=seen)
    assert set(seen) <= set(by) and len(seen) == 8
    assert ("spatial Gauss of the DoG" in seen) == cfg.fx.gauss_first
    assert ("spatial Gauss" in seen) != cfg.fx.gauss_first
    for stage, (lo, hi) in seen.items():
        assert by[stage]["lo"] <= lo and hi <= by[stage]["hi"], stage
    # The patterns reach a good part of each range (the bounds are not loose by 2**k).
    assert seen["dog vertical g1"][1] == by["dog vertical g1"]["hi"]
    assert seen["temporal (all fT)"][1] > by["temporal (all fT)"]["hi"] / 64


# --- node memory -------------------------------------------------------------------------
def _small_forest(cfg):
    """A valid random forest for the small configuration (structure only matters here)."""
    from tauflow.model.forest import Forest
    rng = np.random.default_rng(5)
    T, N = cfg.n_trees, 2 * 8 - 1
    feature = np.full((T, N), -1, np.int16)
    left = np.full((T, N), -1, np.int16)
    right = np.full((T, N), -1, np.int16)
    thr = np.zeros((T, N))
    for t in range(T):
        # complete tree of depth 3 in preorder
        def build(i, depth, nxt):
            if depth == 3:
                return nxt
            feature[t, i] = rng.integers(cfg.n_inputs)
            thr[t, i] = rng.normal(-4, 3)
            left[t, i] = nxt
            nxt = build(nxt, depth + 1, nxt + 1)
            right[t, i] = nxt
            return build(nxt, depth + 1, nxt + 1)
        build(0, 0, 1)
    value = rng.uniform(-3, 3, (T, N))
    return Forest(feature, thr, left, right, value, np.full(T, N, np.int32), cfg, {})


@pytest.fixture(scope="module")
def real_features():
    cfg = DEFAULT
    forest = load_default(cfg)
    fm = fixed.FixedModel(cfg, forest)
    img = data.eval_image(data.EVAL_IMAGES[3])
    seq = sequences.translation(img, -3.2, 1.7, cfg.nt)
    rows, cols = np.arange(40, 200, 6), np.arange(40, 280, 6)
    ex, ey = fm.energies(fixed.dog(seq.frames, cfg), rows, cols)
    fx_, _ = fm.inputs(ex, ey)
    fy_, _ = fm.inputs(ey, ex)
    x = np.concatenate([fx_.reshape(-1, cfg.n_inputs), fy_.reshape(-1, cfg.n_inputs)])
    return cfg, forest, fm, x


def test_memory_image_round_trips(real_features, tmp_path):
    cfg, forest, fm, x = real_features
    qf = fm.qforest
    write_image(qf, tmp_path / "img")
    back = read_image(tmp_path / "img", cfg)
    assert back.words() == qf.words()
    a, da = qf.traverse(x)
    b, db = back.traverse(x)
    assert np.array_equal(a, b) and np.array_equal(da, db)
    lines = (tmp_path / "img" / "tree_00.hex").read_text().split()
    digits = (node_word_bits(cfg) + 3) // 4
    assert len(lines) == forest.n_nodes[0] and all(len(v) == digits for v in lines)
    assert da.max() <= cfg.max_depth


def test_node_memory_is_in_preorder(real_features):
    """A random forest's trainer numbers nodes best first (the boosted trainer already
    in preorder); the node memory renumbers them in preorder (left child = next word,
    so only the right child is stored) and walks to the same leaves.  A forest whose
    left child is not the next node has no memory image."""
    from tauflow.model.config import PAPER

    cfg, forest, fm, x = real_features
    paper = load_default(PAPER)
    for f, c, qf, scrambled in ((forest, cfg, fm.qforest, False),
                                (paper, PAPER, QuantForest.from_forest(paper, PAPER), True)):
        split = f.feature >= 0
        # not preorder as trained (the random forest)
        assert (f.left[split] != np.nonzero(split)[1] + 1).any() == scrambled
        t, k = np.nonzero(qf.feature >= 0)
        assert np.array_equal(qf.left[t, k], k + 1)
        old = preorder(f)[3]
        n = np.arange(f.feature.shape[0])[:, None]
        assert np.array_equal(np.sort(qf.leaf[qf.feature < 0]),
                              np.sort(quantize(f.value[n, old], c.fx.leaf)[qf.feature < 0]))
    qf = fm.qforest
    bad = QuantForest(*(a.copy() for a in (qf.feature, qf.threshold, qf.left, qf.right,
                                           qf.leaf, qf.n_nodes)), cfg)
    bad.left[0, 0] = 2
    with pytest.raises(ValueError, match="tree 0 node 0: left child 2"):
        bad.words()


def test_quantised_thresholds_make_the_float_comparisons(real_features):
    """On codes the fixed model produces, ``code <= T`` equals ``code / scale <= t``."""
    cfg, forest, fm, x = real_features
    qf = fm.qforest
    scale = feature_scale(cfg)
    old = preorder(forest)[3]                   # the float forest's node of each word
    t, k = np.nonzero(qf.feature >= 0)
    n = old[t, k]
    f = forest.feature[t, n]
    assert np.array_equal(qf.feature[t, k], f)
    for delta in (-1, 0, 1):
        c = qf.threshold[t, k] + delta
        assert np.array_equal(c <= qf.threshold[t, k], c / scale[f] <= forest.threshold[t, n])
    # ... and the float forest on the dequantised features agrees with the integer walk
    # except where float32 rounding of the feature moves it across a threshold.
    leaves, _ = qf.traverse(x)
    fl = forest.tree_values((x / scale).astype(np.float32))
    agree = np.isclose(leaves * cfg.fx.leaf.lsb, fl, atol=cfg.fx.leaf.lsb / 2 + 1e-9)
    assert agree.mean() > 0.999


# --- the whole model ---------------------------------------------------------------------
def test_fixed_flow_follows_the_float_model(real_features):
    cfg, forest, fm, _ = real_features
    img = data.eval_image(data.EVAL_IMAGES[5])
    seq = sequences.translation(img, 2.6, -0.9, cfg.nt)
    rows, cols = np.arange(40, 200, 8), np.arange(40, 280, 8)
    a = FloatModel(cfg, forest).flow_window(seq.frames, rows, cols)
    b = fm.flow_window(seq.frames, rows, cols)
    ok = a[2] & a[3]
    assert ok.mean() > 0.8 and np.array_equal(a[2], b[2])
    for k in (0, 1):
        d = np.abs(a[k] - b[k])[ok]
        assert d.mean() < 0.02 and np.median(d) < 0.01
    assert np.all(b[0] * 2**cfg.fx.flow.frac == np.rint(b[0] * 2**cfg.fx.flow.frac))


def test_temporal_pre_add_equals_direct_form():
    cfg = DEFAULT
    d = np.random.default_rng(6).integers(-2000, 2000, (cfg.nt, 7, 9))
    re, im = fixed.temporal(d, cfg)
    tp, sh = fixed.taps(cfg), fixed.shifts(cfg)
    for f in range(len(cfg.ft_pos)):
        # direct: sum_u h(-u) d[c+u] with h(-u) = hr(u) - i hi(u)  (taps index c+u)
        c = cfg.nt // 2
        acc_r = sum(tp.temporal_re[f, c + u] * d[c + u] for u in range(-c, c + 1))
        acc_i = sum(-tp.temporal_im[f, c + u] * d[c + u] for u in range(-c, c + 1))
        assert np.array_equal(re[f], saturate(round_shift(acc_r, sh["temporal"]), cfg.fx.temporal))
        assert np.array_equal(im[f], saturate(round_shift(acc_i, sh["temporal"]), cfg.fx.temporal))


def test_streaming_fixed_run_and_codes():
    cfg = small_config()
    forest = _small_forest(cfg)
    img = data.validation_images(1)[0][1][60:124, 80:176]
    seq = sequences.looming(img, 0.02, cfg.nt + 1)
    out = list(fixed.FixedModel(cfg, forest).run(seq.frames))
    assert [r.frame for r in out] == [cfg.nt - 1, cfg.nt]
    r = out[0]
    c = r.codes
    assert set(c) == {"vx", "vy", "div2", "div_s", "ttc"}
    assert np.array_equal(r.vx, c["vx"] * cfg.fx.flow.lsb)
    assert ((c["ttc"] == fixed.INVALID(cfg)) == ~r.div_valid).all()
    again = fixed.FixedModel(cfg, forest).from_flow(r.frame, r.vx, r.vy, r.valid_x, r.valid_y)
    assert np.array_equal(again.codes["ttc"], c["ttc"])


def test_op_counts_show_the_savings():
    oc = fixed.op_counts(DEFAULT)
    assert oc["used"]["DoG (2 separable Gaussians, pre-add)"][0] == 4 * 21
    assert oc["used"]["temporal Gabor (fT >= 0, pre-add)"][0] == 8 * (8 + 7) + 8
    assert oc["direct_total"][0] > 4 * oc["used_total"][0]


# --- TTC calibration ---------------------------------------------------------------------
def test_calibration_inverse_and_identity():
    from tauflow.model.ttc import IDENTITY, Calibration
    cal = Calibration(1.08, 0.9)
    d = np.geomspace(1e-3, 0.5, 50)
    assert np.allclose(cal.measured_div(cal.true_div(d)), d)
    assert np.allclose(IDENTITY.true_div(d), d, rtol=1e-14, atol=0)
    assert cal.true_div(np.array([0.0, -0.01])).tolist() == [0.0, -0.01]


def test_calibration_fit_recovers_a_known_bias():
    """Frames whose divergences read low by a known power law: the fit undoes it."""
    from tauflow.model.calibrate import fit
    from tauflow.model.ttc import Calibration
    cfg = DEFAULT
    true = Calibration(1.12, 0.93)
    rng = np.random.default_rng(8)
    frames = []
    for gt in np.linspace(0.5, 5.0, 40):
        d_true = 2.0 / (gt * cfg.fps + cfg.latency)
        d = true.measured_div(d_true * np.exp(rng.normal(0, 0.02, 500)))
        frames.append((gt, d))
    cal, info = fit(frames, cfg)
    assert abs(cal.a - true.a) < 0.03 and abs(cal.c - true.c) < 0.03
    assert info["rms_after"] < 0.3 * info["rms_before"]


def test_calibration_frames_with_sensor_noise(monkeypatch):
    """``collect(noise=, flicker=)`` runs the model on each sequence through
    ``sensor_noise`` seeded by its index (the validation protocol of ``tauflow ablate
    --ttc``), and ``frame_rms`` is the error ``fit`` minimises."""
    from tauflow.model import calibrate
    from tauflow.model.train import small_forest
    forest = small_forest()
    cfg = forest.config.replace(image_size=(48, 64))
    model = FloatModel(cfg, forest)
    images = data.validation_images(1, size=cfg.image_size)
    seen = []
    real = calibrate.sensor_noise
    monkeypatch.setattr(calibrate, "sensor_noise",
                        lambda f, s, k, seed: seen.append((s, k, seed)) or real(f, s, k, seed))
    noisy = calibrate.collect(model, cfg, images, every=2, jobs=1, progress=False,
                              baselines=False, noise=4.0, flicker=0.05)
    assert seen == [(4.0, 0.05, 0)]
    clean = calibrate.collect(model, cfg, images, every=2, jobs=1, progress=False,
                              baselines=False)
    assert seen == [(4.0, 0.05, 0)] and not noisy["farneback"] and not clean["dis"]
    a, b = dict(noisy["model"]), dict(clean["model"])   # by true TTC (one frame each)
    both = a.keys() & b.keys()
    assert len(both) >= 10 and any(not np.array_equal(a[k], b[k]) for k in both)
    cal, info = calibrate.fit(clean["model"], cfg)
    assert calibrate.frame_rms(clean["model"], cal, cfg) == info["rms_after"]
    assert calibrate.frame_rms(clean["model"], calibrate.IDENTITY, cfg) == info["rms_before"]


def test_calibrated_lut_matches_the_calibrated_float_ttc():
    from tauflow.model import ttc
    from tauflow.model.ttc import Calibration
    cfg = DEFAULT
    cal = Calibration(1.1, 0.92)
    scale = 2.0**cfg.fx.div.frac
    rng = np.random.default_rng(9)
    d = rng.integers(1, int(0.15 * scale), 20000)
    t = ttc.ttc_seconds(d / scale, np.ones(d.shape, bool), cfg, cal)
    codes = fixed.ttc_codes(d, np.ones(d.shape, bool), cfg, cal)
    near = np.clip(np.round((t - cfg.ttc_min) / cfg.ttc_step), 0, None)
    sel = (t < cfg.ttc_max) & (np.abs((t - cfg.ttc_min) / cfg.ttc_step % 1 - 0.5) > 1e-3)
    assert sel.sum() > 1000 and np.array_equal(codes[sel], near[sel])
