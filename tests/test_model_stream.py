"""The streaming models (``model.run``, :mod:`tauflow.model.stream`) against the direct
form (``model.run_reference``, the stage functions): equal for the fixed-point model,
within 1e-9 for the float model, from a stream's first window and after a restart."""

import numpy as np
import pytest

from tauflow.model import data, energy, fixed, sequences
from tauflow.model.config import DEFAULT, small_config
from tauflow.model.fixedpoint import log2_fixed
from tauflow.model.forest import (HEAP_DEPTH, Forest, ForestError, SklearnTrees,
                                  load_default)
from tauflow.model.nodemem import QuantForest
from tauflow.model.pipeline import FloatModel
from tauflow.model.stream import (_integral, band_matrix, filter_first, filter_last,
                                  log2_fixed_f64)

FIELDS = ("vx", "vy", "valid_x", "valid_y", "div", "div_ok", "div_s", "div_valid", "ttc")


def random_forest(cfg, seed=5, depth=5):
    """A valid forest for ``cfg`` with splits on every input, thresholds where the
    features lie (log2 ratios are negative)."""
    rng = np.random.default_rng(seed)
    T, N = cfg.n_trees, 2 ** (depth + 1) - 1
    feature = np.full((T, N), -1, np.int16)
    left = np.full((T, N), -1, np.int16)
    right = np.full((T, N), -1, np.int16)
    thr = np.zeros((T, N))
    raw = cfg.feature == "raw"
    for t in range(T):
        def build(i, d, nxt):
            if d == depth:
                return nxt
            f = rng.integers(cfg.n_inputs)
            feature[t, i] = f
            opp = not raw and (f % (cfg.n_inputs // (2 if cfg.cross_channel else 1))
                               >= cfg.n_features)
            thr[t, i] = (rng.normal(0, 1.5) if opp else
                         10.0 ** rng.uniform(-2, 4) if raw else rng.normal(-5, 2))
            left[t, i] = nxt
            nxt = build(nxt, d + 1, nxt + 1)
            right[t, i] = nxt
            return build(nxt, d + 1, nxt + 1)
        build(0, 0, 1)
    value = rng.uniform(-3, 3, (T, N))
    return Forest(feature, thr, left, right, value, np.full(T, N, np.int32), cfg, {})


def _image(h, w, y0=60, x0=80):
    return data.validation_images(1)[0][1][y0:y0 + h, x0:x0 + w]


def _looming(cfg, n, h=40, w=56, rate=0.03, **kw):
    return sequences.looming(_image(h, w, **kw), rate, n).frames


def _same(a, b, fixed_model, tol=1e-9):
    assert a.frame == b.frame
    for k in FIELDS:
        x, y = getattr(a, k), getattr(b, k)
        if fixed_model or x.dtype == bool:
            assert np.array_equal(x, y, equal_nan=x.dtype != bool), k
        else:
            assert np.array_equal(np.isnan(x), np.isnan(y)), k
            assert np.array_equal(np.isinf(x), np.isinf(y)), k
            fin = np.isfinite(x)
            np.testing.assert_allclose(x[fin], y[fin], rtol=tol, atol=tol, err_msg=k)
    if fixed_model:
        assert a.codes.keys() == b.codes.keys()
        for k in a.codes:
            assert np.array_equal(a.codes[k], b.codes[k]), k


def _models(cfg, forest):
    return [(FloatModel(cfg, forest), False), (fixed.FixedModel(cfg, forest), True)]


# --- building blocks -------------------------------------------------------------------
@pytest.mark.parametrize("b", [1, 4, 7])
def test_banded_filters_are_the_convolution(b):
    rng = np.random.default_rng(0)
    taps = rng.integers(-2**17, 2**17, (3, 9)).astype(np.float64)
    x = rng.integers(0, 256, (13, 11)).astype(np.float64)
    r = 4
    m = band_matrix(taps, b)
    # along the last axis
    nb = -(-x.shape[1] // b)
    xp = np.zeros((x.shape[0], nb * b + 8))
    xp[:, r:r + x.shape[1]] = x
    out = filter_last(xp, m, np.empty((x.shape[0], nb, b * 3)))
    out = out.reshape(x.shape[0], nb * b, 3)[:, :x.shape[1]]
    for f in range(3):
        want = x @ energy.conv_matrix(taps[f], x.shape[1]).T
        assert np.array_equal(out[..., f], want)
    # along the first axis
    nb = -(-x.shape[0] // b)
    xp = np.zeros((nb * b + 8, x.shape[1]))
    xp[r:r + x.shape[0]] = x
    out = filter_first(xp, m, np.empty((nb, 3 * b, x.shape[1])))
    out = out.reshape(nb, 3, b, -1).transpose(1, 0, 2, 3).reshape(3, nb * b, -1)[:, :x.shape[0]]
    for f in range(3):
        assert np.array_equal(out[f], energy.conv_matrix(taps[f], x.shape[0]) @ x)


def test_integrality_check():
    _integral(np.array([1.0, -3.0, 2.0**50]))
    with pytest.raises(ArithmeticError):
        _integral(np.array([1.0, 2.5]))


def test_log2_from_float_bits_is_the_leading_one_log2():
    rng = np.random.default_rng(2)
    x = np.concatenate([[0, 1, 2, 3, 63, 64, 65], 2 ** np.arange(52),
                        2 ** np.arange(1, 52) - 1, rng.integers(1, 2**51, 5000)])
    for k, f in ((6, 6), (10, 12), (3, 2)):
        assert np.array_equal(log2_fixed_f64(x.astype(np.float64), k, f), log2_fixed(x, k, f))


def test_compiled_trees_walk_as_the_numpy_walk():
    forest = load_default(DEFAULT)
    rng = np.random.default_rng(3)
    x = rng.normal(-5, 3, (3000, DEFAULT.n_inputs)).astype(np.float32)
    # features exactly at a threshold, and missing ones
    t, n = np.nonzero(forest.feature >= 0)
    pick = rng.integers(len(t), size=300)
    x[np.arange(300), forest.feature[t[pick], n[pick]]] = forest.threshold[t[pick], n[pick]]
    x[300:310, :5] = np.nan
    assert np.array_equal(forest.compiled().apply(x), forest.leaf_index(x))
    assert np.array_equal(SklearnTrees.of(forest).apply(x), forest.leaf_index(x))
    assert np.array_equal(forest.predict_fast(x), forest.predict(x))
    assert np.array_equal(forest.compiled().apply(np.asfortranarray(x)), forest.leaf_index(x))
    # the walk's own layout, feature-major (the streams' forest inputs)
    xt = np.ascontiguousarray(x.T)
    assert np.array_equal(forest.compiled().apply(xt, by_feature=True), forest.leaf_index(x))
    assert np.array_equal(forest.predict_fast(xt, by_feature=True), forest.predict(x))
    with pytest.raises(ValueError, match="expected"):
        forest.compiled().apply(x[:50], by_feature=True)   # 50 features, not 100
    # features at the float32s either side of a threshold (the walk's float32 thresholds)
    pick = rng.integers(len(t), size=300)
    thr32 = forest.threshold[t[pick], n[pick]].astype(np.float32)
    for near in (thr32, np.nextafter(thr32, np.float32(np.inf)),
                 np.nextafter(thr32, np.float32(-np.inf))):
        y = x[1000:1300].copy()
        y[np.arange(300), forest.feature[t[pick], n[pick]]] = near
        assert np.array_equal(forest.compiled().apply(y), forest.leaf_index(y))
    qf = QuantForest.from_forest(forest, DEFAULT)
    codes = rng.integers(-2**23, 2**23, (2000, DEFAULT.n_inputs))
    codes[:200, :] = rng.integers(-2000, 100, (200, DEFAULT.n_inputs))
    assert np.array_equal(qf.leaves_fast(codes), qf.traverse(codes)[0])
    # the leaves summed in the walk: the gathered (T, n) leaves' sum, bit for bit
    node = forest.leaf_index(x)
    gathered = forest.value[np.arange(forest.n_trees)[:, None], node]
    summed = forest.compiled().leaf_sum(x, forest.value)
    assert summed.dtype == np.float64 and np.array_equal(summed, gathered.sum(axis=0))
    codes_sum = qf.compiled().leaf_sum(codes, qf.leaf)
    assert codes_sum.dtype == qf.leaf.dtype
    assert np.array_equal(qf.compiled().leaf_sum(codes.T, qf.leaf, by_feature=True), codes_sum)
    assert np.array_equal(codes_sum, qf.traverse(codes)[0].sum(axis=0))
    assert forest.compiled().leaf_sum(x[:0], forest.value).shape == (0,)
    assert SklearnTrees.of(qf).apply(codes).shape == (qf.n_trees, len(codes))


def test_compiled_trees_renumber_any_node_order():
    """A tree stored breadth first (as scikit-learn's best-first builder numbers nodes:
    parents before children, not pre-order) walks to the same leaves; a 'tree' whose
    children loop back is refused."""
    forest = load_default(DEFAULT)
    rng = np.random.default_rng(4)
    T, n = 3, int(forest.n_nodes[0])
    inv, k = [0], 0                                          # old index at each new one
    while k < len(inv):
        i = inv[k]
        if forest.feature[0, i] >= 0:
            inv += [int(forest.right[0, i]), int(forest.left[0, i])]
        k += 1
    inv = np.asarray(inv)
    perm = np.argsort(inv)                                   # new index of each node
    assert len(inv) == n and not np.array_equal(inv, np.arange(n))
    f, lft, rgt = (np.full((T, n), -1, np.int16) for _ in range(3))
    thr, val = np.zeros((T, n)), np.zeros((T, n))
    for k in range(T):
        old = inv
        f[k] = forest.feature[0, old]
        split = f[k] >= 0
        lft[k] = np.where(split, perm[np.maximum(forest.left[0, old], 0)], -1)
        rgt[k] = np.where(split, perm[np.maximum(forest.right[0, old], 0)], -1)
        thr[k], val[k] = forest.threshold[0, old], forest.value[0, old] + k
    shuffled = Forest(f, thr, lft, rgt, val, np.full(T, n, np.int32), forest.config, {})
    x = rng.normal(-5, 3, (2000, DEFAULT.n_inputs)).astype(np.float32)
    assert np.array_equal(shuffled.compiled().apply(x), shuffled.leaf_index(x))
    assert np.array_equal(shuffled.compiled().apply(x)[0], perm[forest.leaf_index(x)[0]])
    assert np.array_equal(shuffled.predict_fast(x), shuffled.predict(x))
    want = forest.value[0][forest.leaf_index(x)[0]]
    assert np.array_equal(shuffled.tree_values(x)[0], want)
    looped = Forest(f[:1].copy(), thr[:1], lft[:1].copy(), rgt[:1].copy(), val[:1],
                    np.array([n], np.int32), forest.config, {})
    looped.left[0, 0] = 0
    with pytest.raises(ForestError, match="not one tree"):
        looped.compiled()


def _chain(depth: int, n_features: int):
    """One tree's node arrays, as ``Forest._from_trees`` takes them (feature, left,
    right, threshold, value): a chain of ``depth`` splits, each right child a leaf."""
    n = 2 * depth + 1
    f, lft, rgt = (np.full(n, -1, np.int16) for _ in range(3))
    thr, val = np.zeros(n), np.arange(n, dtype=np.float64)
    for d in range(depth):
        k = 2 * d
        f[k], lft[k], rgt[k], thr[k] = d % n_features, k + 2, k + 1, 0.5 * d
    return f, lft, rgt, thr, val


def test_heap_walk_sums_the_pre_order_walks_leaves():
    """The branch-free walk of complete trees (:func:`forest_sum_heap`, eight columns at
    once, tiles of HEAP_TILE) sums the leaves the pre-order walk reaches, bit for bit: a
    column count that is neither a multiple of 8 nor of the tile, NaN features (right),
    features at a threshold (left), a tree far shallower than the others (its leaves
    copied down); a tree deeper than HEAP_DEPTH keeps the pre-order walk."""
    from tauflow.model.kernels import HEAP_TILE
    forest = load_default(DEFAULT)
    ct = forest.compiled()
    assert ct.heap is not None and ct.heap[0] == int(forest.config.max_depth)
    rng = np.random.default_rng(5)
    n = 2 * HEAP_TILE + 13
    x = rng.normal(-5, 3, (n, DEFAULT.n_inputs)).astype(np.float32)
    x[::7, ::3] = np.nan
    t, k = np.nonzero(forest.feature >= 0)
    pick = rng.integers(len(t), size=200)
    x[np.arange(200) * 2, forest.feature[t[pick], k[pick]]] = forest.threshold[t[pick], k[pick]]
    gathered = forest.value[np.arange(forest.n_trees)[:, None], forest.leaf_index(x)]
    for m in (n, 7, 8, 9, HEAP_TILE, HEAP_TILE + 1):
        assert np.array_equal(ct.leaf_sum(x[:m], forest.value), gathered[:, :m].sum(axis=0))
    # two default trees and a chain of depth 3 (padded down to the default's depth)
    default = [tuple(a[i, :forest.n_nodes[i]] for a in (forest.feature, forest.left,
                                                          forest.right, forest.threshold,
                                                          forest.value)) for i in (0, 1)]
    mixed = Forest._from_trees([_chain(3, DEFAULT.n_inputs), *default], forest.config, {})
    assert mixed.compiled().heap[0] == ct.heap[0]
    y = np.repeat(np.float32([[0.0, 0.6, 1.2] + [0.0] * (DEFAULT.n_inputs - 3)]), 3, axis=0)
    y[1, :3], y[2, :3] = [1.0, 0.0, 0.0], [0.0, 0.0, 9.0]
    for z in (x, y):
        want = mixed.value[np.arange(3)[:, None], mixed.leaf_index(z)].sum(axis=0)
        assert np.array_equal(mixed.compiled().leaf_sum(z, mixed.value), want)
    deep = Forest._from_trees([_chain(HEAP_DEPTH + 1, DEFAULT.n_inputs)], forest.config, {})
    assert deep.compiled().heap is None
    z = rng.normal(3, 3, (50, DEFAULT.n_inputs)).astype(np.float32)
    assert np.array_equal(deep.predict_fast(z), deep.predict(z))


# --- the stream against the direct form ------------------------------------------------
@pytest.mark.parametrize("changes", [{}, {"cross_channel": True},
                                     {"feature": "raw", "opponent": False}])
def test_stream_equals_direct_form(changes):
    cfg = small_config(**changes)
    forest = random_forest(cfg)
    frames = _looming(cfg, cfg.nt + 2)
    for model, is_fixed in _models(cfg, forest):
        new = list(model.run(frames))
        ref = list(model.run_reference(frames))
        assert [r.frame for r in new] == [r.frame for r in ref] == [cfg.nt - 1, cfg.nt, cfg.nt + 1]
        for a, b in zip(new, ref):
            _same(a, b, is_fixed)
        assert new[0].valid.any() and (new[0].vx != 0).any()


def test_stream_energies_equal_the_stage_functions():
    cfg = small_config()
    forest = random_forest(cfg)
    frames = _looming(cfg, cfg.nt, h=30, w=50)
    for model, is_fixed in _models(cfg, forest):
        s = model.stream(keep_energies=True)
        for f in frames:
            s.push(f)
        got = s.energies()
        dogs = np.stack([model.dog(f) for f in frames])
        want = model.energies(dogs)
        for g, w in zip(got, want):
            assert g.shape == w.shape
            if is_fixed:
                assert np.array_equal(g, w)
            else:
                np.testing.assert_allclose(g, w, rtol=1e-9, atol=1e-9 * w.max())


def test_first_frames_restart_and_size_change():
    cfg = small_config()
    forest = random_forest(cfg)
    a = _looming(cfg, cfg.nt + 1, rate=0.02)
    b = sequences.translation(_image(40, 56, 100, 30), 0.7, -0.4, cfg.nt + 1).frames
    c = _looming(cfg, cfg.nt, h=33, w=47, x0=20)
    for model, is_fixed in _models(cfg, forest):
        ref_b = list(model.run_reference(b))
        with model.stream(jobs=2) as s:
            assert s.count == 0
            for k in range(cfg.nt - 1):                  # the window is not full yet
                assert s.push(a[k]) is None
            _same(s.push(a[cfg.nt - 1]), next(model.run_reference(a)), is_fixed)
            s.reset()                                    # a new sequence, same size
            assert s.count == 0
            got = [s.push(f) for f in b]
            assert got[:cfg.nt - 1] == [None] * (cfg.nt - 1)
            for g, r in zip(got[cfg.nt - 1:], ref_b):
                _same(g, r, is_fixed)
            got = [s.push(f) for f in c]                 # another size: starts anew
            assert got[:cfg.nt - 1] == [None] * (cfg.nt - 1)
            _same(got[-1], next(model.run_reference(c)), is_fixed)


def test_every_and_jobs_and_voting():
    cfg = small_config()
    forest = random_forest(cfg)
    frames = _looming(cfg, cfg.nt + 4)
    model = fixed.FixedModel(cfg, forest)
    one = list(model.run(frames, every=2, jobs=1))
    two = list(model.run(frames, every=2, jobs=2))
    ref = list(model.run_reference(frames, every=2))
    assert [r.frame for r in one] == [r.frame for r in ref] == [4, 6, 8]
    for a, b, r in zip(one, two, ref):
        _same(a, r, True)
        _same(b, r, True)
    vote = FloatModel(DEFAULT, None, "voting")
    f = sequences.translation(_image(60, 64), 1.0, 0.0, DEFAULT.nt).frames
    _same(next(vote.run(f)), next(vote.run_reference(f)), False)


def test_full_configuration_stream_equals_direct_form():
    """The default configuration and the shipped forest on a small real-image sequence."""
    forest = load_default(DEFAULT)
    img = data.eval_image("Army")[70:166, 60:180]
    frames = sequences.translation(img, 1.3, -0.7, DEFAULT.nt + 1).frames
    for model, is_fixed in _models(DEFAULT, forest):
        new = list(model.run(frames))
        ref = list(model.run_reference(frames))
        assert len(new) == len(ref) == 2
        for a, b in zip(new, ref):
            _same(a, b, is_fixed)
        assert new[0].flow_valid.mean() > 0.05


def test_stream_rejects_bad_frames():
    cfg = small_config()
    s = FloatModel(cfg, random_forest(cfg)).stream()
    with pytest.raises(ValueError):
        s.push(np.zeros((3, 4, 5), np.uint8))


# --- the fast stream against the NumPy stream it replaced -------------------------------
def _identical(a, b):
    assert a.frame == b.frame
    for k in FIELDS:
        assert np.array_equal(getattr(a, k), getattr(b, k), equal_nan=getattr(a, k).dtype != bool), k
    assert (a.codes is None) == (b.codes is None)
    for k in a.codes or ():
        assert np.array_equal(a.codes[k], b.codes[k]), k


@pytest.mark.parametrize("changes", [{}, {"cross_channel": True},
                                     {"feature": "raw", "opponent": False},
                                     {"feature": "raw"}])
def test_fast_stream_equals_the_numpy_stream(changes):
    """Fixed: every output and kept energy the same bits.  Float (spatial filters before
    the temporal one, log2 to a few ulp): within 1e-9, the energies within 1e-9 of the
    largest."""
    cfg = small_config(**changes)
    forest = random_forest(cfg)
    frames = _looming(cfg, cfg.nt + 2, h=37, w=53)
    for model, is_fixed in _models(cfg, forest):
        for jobs in (1, 2):
            new = model.stream(jobs, keep_energies=True, fast=True)
            old = model.stream(jobs, keep_energies=True, fast=False)
            n = 0
            for f in frames:
                a, b = new.push(f), old.push(f)
                assert (a is None) == (b is None)
                if a is None:
                    continue
                if is_fixed:
                    _identical(a, b)
                else:
                    _same(a, b, False)
                for g, w in zip(new.energies(), old.energies()):
                    if is_fixed:
                        assert np.array_equal(g, w)
                    else:
                        np.testing.assert_allclose(g, w, rtol=1e-9, atol=1e-9 * w.max())
                n += 1
            assert n == 3


def test_fast_stream_on_the_shipped_forest_and_voting():
    """Real-image sequence, default configuration: fixed bit-identical; float and
    voting outputs identical too (differences at float rounding level do not reach them
    here), else within 1e-9."""
    forest = load_default(DEFAULT)
    img = data.eval_image("Army")[70:166, 60:180]
    frames = sequences.translation(img, 1.3, -0.7, DEFAULT.nt + 1).frames
    models = _models(DEFAULT, forest) + [(FloatModel(DEFAULT, None, "voting"), False)]
    for model, is_fixed in models:
        new = list(model.run(frames))
        old = list(model.run(frames, fast=False))
        assert len(new) == len(old) == 2
        for a, b in zip(new, old):
            _same(a, b, is_fixed)
            assert np.array_equal(a.vx, b.vx) and np.array_equal(a.vy, b.vy)


def test_fast_log2_within_two_ulp_of_numpy():
    from tauflow.model.kernels import log2_array
    rng = np.random.default_rng(4)
    x = np.concatenate([10.0 ** rng.uniform(-307, 307, 20000), 1 + rng.random(2000) * 1e-6,
                        [1.0, 2.0, 0.5, np.sqrt(2), np.sqrt(0.5), np.finfo(float).tiny,
                         np.finfo(float).max]])
    got = np.empty_like(x)
    log2_array(x, got, np.empty(x.size, np.int64), np.empty(x.size, np.int64))
    want = np.log2(x)
    assert np.array_equal(got[want == 0], want[want == 0])
    nz = want != 0
    assert (np.abs(got - want)[nz] <= 2 * np.spacing(np.abs(want[nz]))).all()


def test_compiled_fixed_kernels_refuse_a_product_that_is_not_an_integer():
    from tauflow.model.kernels import round_sat_checked
    v = np.array([[[4.0, -6.0, 2.0**50]]])
    assert round_sat_checked(v, 1.0, 0.5, -4.0, 2.0**49)
    assert v.tolist() == [[[2.0, -3.0, 2.0**49]]]                    # half up, saturated
    assert not round_sat_checked(np.array([[[1.0, 2.5]]]), 1.0, 0.5, -4.0, 4.0)
