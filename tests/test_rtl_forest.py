"""Tree engines and the forest stage against the bit-accurate model.

Two tiers: amaranth.sim unit tests (engine cycle counts, averaging and saturation), and
cocotb + Verilator runs of the emitted Verilog on real features of the shipped default
forest and on random trees of the small configuration, each under no, periodic and
seeded random stalls on input and output.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from amaranth.sim import Simulator

from tauflow.model.config import DEFAULT, small_config
from tauflow.model.fixed import FixedModel, average_terms
from tauflow.model.fixedpoint import saturate, shift_add
from tauflow.model.nodemem import QuantForest
from tauflow.rtl.forest import Forest, forest_cycles
from tauflow.rtl.tree_engine import TreeEngine, node_depth
from tauflow.sim import runner

# --- test data -----------------------------------------------------------------------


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
def default_set():
    """Real features: the shipped default forest on translations of Middlebury images
    (three 15-frame windows, 250 pixels each, both channels).  The model gets the
    quantised forest (no TTC calibration: the forest stage does not use it)."""
    from tauflow.model.data import eval_image
    from tauflow.model.forest import load_default
    from tauflow.model.sequences import translation
    cfg = DEFAULT
    fm = FixedModel(cfg, QuantForest.from_forest(load_default(), cfg))
    rows = np.arange(60, 180, 12)
    cols = np.arange(60, 260, 8)
    fx, fy, okx, oky = [], [], [], []
    for name, vx, vy in (("Army", 1.3, -0.7), ("Grove", -3.1, 2.4), ("Yosemite", 0.4, 5.6)):
        seq = translation(eval_image(name), vx, vy, cfg.nt)
        dogs = np.stack([fm.dog(f) for f in seq.frames])
        ex, ey = fm.energies(dogs, rows, cols)
        a, ta = fm.inputs(ex, ey)
        b, tb = fm.inputs(ey, ex)
        _, okx_ = fm.speed_codes(ex, ey)
        _, oky_ = fm.speed_codes(ey, ex)
        fx.append(a.reshape(-1, cfg.n_inputs))
        fy.append(b.reshape(-1, cfg.n_inputs))
        okx.append(okx_.ravel())
        oky.append(oky_.ravel())
    return cfg, fm.qforest, np.concatenate(fx), np.concatenate(fy), \
        np.concatenate(okx), np.concatenate(oky)


@lru_cache(maxsize=1)
def small_set():
    cfg = small_config()
    rng = np.random.default_rng(2019)
    qf = random_qforest(cfg, rng)
    n = 600
    fx, fy = random_features(cfg, qf, rng, n), random_features(cfg, qf, rng, n)
    okx, oky = rng.random(n) < 0.8, rng.random(n) < 0.8
    return cfg, qf, fx, fy, okx, oky


def expected(cfg, qf, fx, fy, walkers=1):
    """Model outputs and the stage's exact cycle counts per sample."""
    terms = average_terms(cfg)
    lx, dx = qf.traverse(fx)
    ly, dy = qf.traverse(fy)
    vx = saturate(shift_add(lx.sum(axis=0), terms), cfg.fx.flow)
    vy = saturate(shift_add(ly.sum(axis=0), terms), cfg.fx.flow)
    interval, latency = forest_cycles(dx, dy, walkers)
    return vx, vy, interval, latency


def stream_data(cfg, qf, fx, fy, okx, oky, stall_in, stall_out, seed=1, walkers=1):
    """Test data of ``sim/test_forest.py``.  Stalls are stretched to the stage's mean
    cycles per pixel (shorter ones would hide behind the walks) and mixed with short
    ones by the seeded random pattern."""
    vx, vy, interval, latency = expected(cfg, qf, fx, fy, walkers)
    return {"config": cfg.describe(), "feat_x": fx, "feat_y": fy,
            "ok_x": okx.astype(np.int64), "ok_y": oky.astype(np.int64), "vx": vx, "vy": vy,
            "interval": interval, "latency": latency, "stall_in": stall_in,
            "stall_out": stall_out, "seed": seed, "stall_scale": int(interval.mean())}


def test_model_speed_codes_match_expected():
    """The expected values used here are FixedModel.speed_codes' own."""
    from tauflow.model.data import eval_image
    from tauflow.model.forest import load_default
    from tauflow.model.sequences import translation
    cfg = DEFAULT
    fm = FixedModel(cfg, QuantForest.from_forest(load_default(), cfg))
    seq = translation(eval_image("Army"), 1.3, -0.7, cfg.nt)
    dogs = np.stack([fm.dog(f) for f in seq.frames])
    ex, ey = fm.energies(dogs, np.arange(60, 180, 12), np.arange(60, 260, 8))
    v, _ = fm.speed_codes(ex, ey)
    f, _ = fm.inputs(ex, ey)
    vx, _, _, _ = expected(cfg, fm.qforest, f.reshape(-1, cfg.n_inputs),
                           f.reshape(-1, cfg.n_inputs))
    assert np.array_equal(vx, v.ravel())


# --- amaranth.sim: engine cycle counts, averaging --------------------------------------

def run_engine(cfg, words, samples, walkers=1):
    """Leaf and cycle count of each walk of a TreeEngine under amaranth.sim; with two
    walkers, walker ``w`` takes ``samples[w]`` and both walk at once, each restarting as
    soon as it is done."""
    dut = TreeEngine(cfg, words=words, walkers=walkers)
    if walkers == 1:
        samples = [samples]
    out = [[] for _ in range(walkers)]

    def bench(w):
        async def run(ctx):
            for x in samples[w]:
                ctx.set(dut.features[w], [int(v) for v in x])
                ctx.set(dut.start[w], 1)
                await ctx.tick()
                ctx.set(dut.start[w], 0)
                cycles = 1
                while ctx.get(dut.busy[w]):
                    await ctx.tick()
                    cycles += 1
                out[w].append((ctx.get(dut.leaf[w]), cycles))
        return run

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    for w in range(walkers):
        sim.add_testbench(bench(w))
    sim.run()
    res = [np.array(o).reshape(len(s), 2) for o, s in zip(out, samples)]
    return res[0] if walkers == 1 else res


@pytest.mark.parametrize("which", ["default", "small"])
def test_engine_cycles(which):
    """Every walk takes exactly 2 (d + 1) cycles (d: split nodes visited, the model's
    depth) and ends on the model's leaf; both channels' features.  (The cocotb runs
    check every pixel's latency, set by the slowest tree's walk, exactly too.)"""
    cfg, qf, fx, fy, _, _ = default_set() if which == "default" else small_set()
    n = 120 if which == "default" else 300
    words = qf.words()
    trees = (0, qf.n_trees - 1) if which == "default" else range(qf.n_trees)
    for t in trees:
        x = np.concatenate([fx[:n], fy[:n]])
        leaf, depth = qf.traverse(x)
        res = run_engine(cfg, words[t], x)
        assert np.array_equal(res[:, 0], leaf[t])
        assert np.array_equal(res[:, 1], 2 * (depth[t] + 1))


def test_engine_two_walkers():
    """Two walks at once on the two memory ports, each exactly 2 (d + 1) cycles."""
    cfg, qf, fx, fy, _, _ = small_set()
    n = 300
    t = 1
    res = run_engine(cfg, qf.words()[t], [fx[:n], fy[:n]], walkers=2)
    for r, x in zip(res, (fx[:n], fy[:n])):
        leaf, depth = qf.traverse(x)
        assert np.array_equal(r[:, 0], leaf[t])
        assert np.array_equal(r[:, 1], 2 * (depth[t] + 1))


def test_node_depth():
    assert node_depth(DEFAULT) == 1024
    assert node_depth(small_config()) == 64


def run_forest(cfg, qf, fx, fy, walkers=1):
    """Outputs of the Forest stage under amaranth.sim (no stalls)."""
    dut = Forest(cfg, qf, walkers=walkers)
    got = []

    async def source(ctx):
        for k in range(len(fx)):
            ctx.set(dut.i.payload, {"feat_x": [int(v) for v in fx[k]],
                                    "feat_y": [int(v) for v in fy[k]],
                                    "ok_x": k & 1, "ok_y": (k >> 1) & 1,
                                    "sof": int(k == 0), "eol": 0})
            ctx.set(dut.i.valid, 1)
            await ctx.tick().until(dut.i.ready)
            ctx.set(dut.i.valid, 0)

    async def sink(ctx):
        ctx.set(dut.o.ready, 1)
        while len(got) < len(fx):
            _, _, valid, p = await ctx.tick().sample(dut.o.valid, dut.o.payload)
            if valid:
                got.append((p.vx, p.vy, p.ok_x, p.ok_y, p.sof))

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(source)
    sim.add_testbench(sink)
    sim.run()
    return np.array(got)


@pytest.mark.parametrize("walkers", [1, 2])
def test_forest_saturates(walkers):
    """20 trees of extreme leaves: the shift-add constant of 1/20 is slightly above
    1/20, so the average of 20 maximal leaves saturates; rounding of every other sum."""
    cfg = small_config(n_trees=20, max_depth=3, max_splits=7)
    rng = np.random.default_rng(7)
    qf = random_qforest(cfg, rng)
    qf.leaf[:] = np.where(rng.random(qf.leaf.shape) < 0.5, cfg.fx.leaf.max, cfg.fx.leaf.min)
    n = 40
    fx, fy = random_features(cfg, qf, rng, n), random_features(cfg, qf, rng, n)
    fx[0], fy[0] = cfg.fx.feature.min, cfg.fx.feature.min  # all trees go left at every node
    leftmost = []
    for t in range(cfg.n_trees):
        i = 0
        while qf.feature[t, i] >= 0:
            i = qf.left[t, i]
        leftmost.append(i)
    qf.leaf[np.arange(cfg.n_trees), leftmost] = cfg.fx.leaf.max
    vx, vy, _, _ = expected(cfg, qf, fx, fy)
    assert vx[0] == cfg.fx.flow.max            # saturated (2049 before clamping)
    got = run_forest(cfg, qf, fx, fy, walkers)
    assert np.array_equal(got[:, 0], vx) and np.array_equal(got[:, 1], vy)
    k = np.arange(n)
    assert np.array_equal(got[:, 2], k & 1) and np.array_equal(got[:, 3], (k >> 1) & 1)


# --- cocotb + Verilator ------------------------------------------------------------------

STALL_CASES = [("none", "none"), ("periodic", "periodic"), ("random", "random")]


@pytest.mark.parametrize("stall_in,stall_out", STALL_CASES)
@pytest.mark.parametrize("walkers", [1, 2])
def test_forest_small(stall_in, stall_out, walkers):
    cfg, qf, fx, fy, okx, oky = small_set()
    runner.run(Forest(cfg, qf, walkers=walkers), name=f"forest-small-w{walkers}",
               test_module="test_forest", testcase="forest_stream",
               data=stream_data(cfg, qf, fx, fy, okx, oky, stall_in, stall_out,
                                walkers=walkers))


@pytest.mark.parametrize("stall_in,stall_out", STALL_CASES)
@pytest.mark.parametrize("walkers", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_forest_default(stall_in, stall_out, walkers):
    cfg, qf, fx, fy, okx, oky = default_set()
    runner.run(Forest(cfg, qf, walkers=walkers), name=f"forest-default-w{walkers}",
               test_module="test_forest", testcase="forest_stream",
               data=stream_data(cfg, qf, fx, fy, okx, oky, stall_in, stall_out,
                                walkers=walkers))


@pytest.mark.parametrize("walkers", [1, 2])
def test_forest_rewrite(walkers):
    """Replace one tree through the write port; outputs then match the model with the
    new tree (two walkers: the write shares walker 1's memory port)."""
    cfg, qf, fx, fy, okx, oky = small_set()
    rng = np.random.default_rng(99)
    other = random_qforest(cfg, rng)
    t = 2
    new = QuantForest(*(a.copy() for a in (qf.feature, qf.threshold, qf.left, qf.right,
                                            qf.leaf, qf.n_nodes)), cfg)
    for name in ("feature", "threshold", "left", "right", "leaf"):
        getattr(new, name)[t] = getattr(other, name)[0]
    new.n_nodes[t] = other.n_nodes[0]
    data = stream_data(cfg, qf, fx, fy, okx, oky, "random", "random", walkers=walkers)
    vx2, vy2, i2, l2 = expected(cfg, new, fx, fy, walkers)
    assert not np.array_equal(vx2, data["vx"])
    data.update(wr_tree=t, wr_words=np.array(new.words()[t], np.int64), vx2=vx2, vy2=vy2,
                interval2=i2, latency2=l2)
    runner.run(Forest(cfg, qf, walkers=walkers), name=f"forest-small-w{walkers}",
               test_module="test_forest", testcase="forest_rewrite", data=data)


@pytest.mark.parametrize("which", ["small", "default"])
@pytest.mark.parametrize("walkers", [1, 2])
def test_forest_lint(which, walkers):
    cfg, qf, *_ = default_set() if which == "default" else small_set()
    runner.lint(Forest(cfg, qf, walkers=walkers), name=f"forest-{which}-w{walkers}")


def test_worst_case_cycles():
    """Full configuration (20 trees, depth 11): at most 65 cycles per pixel."""
    cfg = DEFAULT
    d = np.full((cfg.n_trees, 1), cfg.max_depth)
    assert [int(v[0]) for v in forest_cycles(d, d)] == [4 * cfg.max_depth + 5,
                                                        4 * cfg.max_depth + 6] == [49, 50]
    assert [int(v[0]) for v in forest_cycles(d, d, walkers=2)] == [25, 26]
