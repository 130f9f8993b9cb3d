"""Tree engines and the forest stage against the bit-accurate model.

Two tiers: amaranth.sim unit tests (engine cycle counts, averaging and saturation, the
worst-case throughput), and cocotb + Verilator runs of the emitted Verilog on real
features of the shipped default forest and on random trees of the small configuration,
each under no, periodic and seeded random stalls on input and output.  Build settings
``(walkers, lanes)``: ``helpers.SETTINGS``; ``(2, 3)`` is the fast build's
(:data:`tauflow.rtl.pipeline.BUILDS`).
"""

from __future__ import annotations

import json
from functools import lru_cache

import numpy as np
import pytest
from amaranth.sim import Simulator

from tauflow.model.config import DEFAULT, small_config
from tauflow.model.fixed import FixedModel, average_terms
from tauflow.model.fixedpoint import saturate, shift_add
from tauflow.model.nodemem import QuantForest
from tauflow.rtl.forest import Forest, forest_worst_case
from tauflow.rtl.tree_engine import TreeEngine, node_depth
from tauflow.sim import runner

from conftest import record_beats
from helpers import (SETTING_IDS, SETTINGS, STALL_CASES, forest_cycles, random_features,
                     random_qforest, small_set)


def build_name(which: str, walkers: int, lanes: int) -> str:
    return f"forest-{which}-w{walkers}" + ("" if lanes == 1 else f"-l{lanes}")

# --- test data -----------------------------------------------------------------------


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


@lru_cache(maxsize=None)
def forest_set(which: str):
    """``default_set()`` or ``small_set()``, one per worker process (the same ``qforest``
    object for every test, so that :func:`forest_dut` can keep its components)."""
    return default_set() if which == "default" else small_set()


@lru_cache(maxsize=None)
def forest_dut(which: str, walkers: int, lanes: int) -> Forest:
    """The Forest stage of :func:`forest_set` ``(which)``, one object per worker process
    for each setting: its Verilog is generated once (:func:`tauflow.sim.runner.verilog`)
    for every test that builds, lints or simulates it."""
    cfg, qf, *_ = forest_set(which)
    return Forest(cfg, qf, walkers=walkers, lanes=lanes)


def chain_qforest(cfg) -> QuantForest:
    """``cfg.n_trees`` trees that every input walks to the full depth: a chain of
    ``cfg.max_depth`` splits whose threshold is the largest feature code (always left),
    each split's right child a leaf."""
    d, T = cfg.max_depth, cfg.n_trees
    size = 2 * d + 1
    feature = np.full((T, size), -1, np.int64)
    thr, left, right = (np.zeros((T, size), np.int64) for _ in range(3))
    feature[:, :d] = np.arange(d) % cfg.n_inputs
    thr[:, :d] = cfg.fx.feature.max
    left[:, :d] = np.arange(1, d + 1)
    right[:, :d] = 2 * d - np.arange(d)
    rng = np.random.default_rng(5)
    leaf = np.where(feature < 0, rng.integers(cfg.fx.leaf.min, cfg.fx.leaf.max + 1,
                                              (T, size)), 0)
    return QuantForest(feature, thr, left, right, leaf, np.full(T, size, np.int64), cfg)


def expected(cfg, qf, fx, fy, walkers=1, lanes=1):
    """Model outputs and the stage's exact cycle counts per sample."""
    terms = average_terms(cfg)
    lx, dx = qf.traverse(fx)
    ly, dy = qf.traverse(fy)
    vx = saturate(shift_add(lx.sum(axis=0), terms), cfg.fx.flow)
    vy = saturate(shift_add(ly.sum(axis=0), terms), cfg.fx.flow)
    interval, latency = forest_cycles(dx, dy, walkers, lanes)
    return vx, vy, interval, latency


def stream_data(cfg, qf, fx, fy, okx, oky, stall_in, stall_out, seed=1, walkers=1,
                lanes=1):
    """Test data of ``sim/test_forest.py``.  Stalls are stretched to the stage's mean
    cycles per pixel (shorter ones would hide behind the walks) and mixed with short
    ones by the seeded random pattern."""
    vx, vy, interval, latency = expected(cfg, qf, fx, fy, walkers, lanes)
    return {"config": cfg.describe(), "feat_x": fx, "feat_y": fy,
            "ok_x": okx.astype(np.int64), "ok_y": oky.astype(np.int64), "vx": vx, "vy": vy,
            "interval": interval, "latency": latency, "stall_in": stall_in,
            "stall_out": stall_out, "seed": seed,
            "stall_scale": max(1, int(interval.mean()))}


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
    """Leaf and cycle count of each walk of a TreeEngine under amaranth.sim; with more
    walkers, walker ``w`` takes ``samples[w]`` and all walk at once, each restarting as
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
    """Every walk takes exactly 2 d + 3 cycles (d: split nodes visited, the model's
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
        assert np.array_equal(res[:, 1], 2 * depth[t] + 3)


@pytest.mark.parametrize("walkers", [2, 3, 6])
def test_engine_walkers(walkers):
    """Several walks at once, two on the ports of each memory copy (``ceil(walkers /
    2)`` copies), each exactly 2 d + 3 cycles."""
    cfg, qf, fx, fy, _, _ = small_set()
    n = 300 // walkers * 2
    t = 1
    x = np.concatenate([fx, fy])
    samples = [x[w * n:(w + 1) * n] for w in range(walkers)]
    copies = TreeEngine.copies_for(walkers)
    assert copies == (walkers + 1) // 2
    assert TreeEngine.memory_bits(cfg, walkers) == copies * TreeEngine.memory_bits(cfg)
    res = run_engine(cfg, qf.words()[t], samples, walkers=walkers)
    for r, x in zip(res, samples):
        leaf, depth = qf.traverse(x)
        assert np.array_equal(r[:, 0], leaf[t])
        assert np.array_equal(r[:, 1], 2 * depth[t] + 3)


def test_node_depth():
    assert node_depth(DEFAULT) == 1024
    assert node_depth(small_config()) == 64


def run_forest(cfg, qf, fx, fy, walkers=1, lanes=1):
    """Outputs of the Forest stage under amaranth.sim (no stalls); ``run_forest.cycles``
    holds the cycle of every input and output transfer."""
    dut = Forest(cfg, qf, walkers=walkers, lanes=lanes)
    got = []
    t_in, t_out = [], []

    async def source(ctx):
        clock = 0
        for k in range(len(fx)):
            ctx.set(dut.i.payload, {"feat_x": [int(v) for v in fx[k]],
                                    "feat_y": [int(v) for v in fy[k]],
                                    "ok_x": k & 1, "ok_y": (k >> 1) & 1,
                                    "sof": int(k == 0), "eol": 0})
            ctx.set(dut.i.valid, 1)
            while True:
                _, _, ready = await ctx.tick().sample(dut.i.ready)
                clock += 1
                if ready:
                    break
            t_in.append(clock)
        ctx.set(dut.i.valid, 0)

    async def sink(ctx):
        clock = 0
        ctx.set(dut.o.ready, 1)
        while len(got) < len(fx):
            _, _, valid, p = await ctx.tick().sample(dut.o.valid, dut.o.payload)
            clock += 1
            if valid:
                got.append((p.vx, p.vy, p.ok_x, p.ok_y, p.sof))
                t_out.append(clock)

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(source)
    sim.add_testbench(sink)
    sim.run()
    run_forest.cycles = (np.array(t_in), np.array(t_out))
    return np.array(got)


@pytest.mark.parametrize("walkers,lanes", SETTINGS, ids=SETTING_IDS)
def test_forest_saturates(walkers, lanes):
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
    got = run_forest(cfg, qf, fx, fy, walkers, lanes)
    assert np.array_equal(got[:, 0], vx) and np.array_equal(got[:, 1], vy)
    k = np.arange(n)
    assert np.array_equal(got[:, 2], k & 1) and np.array_equal(got[:, 3], (k >> 1) & 1)
    record_beats(len(got))


# --- cocotb + Verilator ------------------------------------------------------------------

def run_stream_forest(which, walkers, lanes, stall_in, stall_out, testcase="forest_stream",
                      data=None):
    """The cocotb stream test of one build; asserts the measured cycles per pixel (no
    stalls: exactly :func:`forest_cycles`') and returns it."""
    cfg, qf, fx, fy, okx, oky = forest_set(which)
    if data is None:
        data = stream_data(cfg, qf, fx, fy, okx, oky, stall_in, stall_out,
                           walkers=walkers, lanes=lanes)
    out = runner.run(forest_dut(which, walkers, lanes),
                     name=build_name(which, walkers, lanes), test_module="test_forest",
                     testcase=testcase, data=data)
    res = json.loads((out / "result.json").read_text())
    # sim/test_forest.py compared every output of each stream (all the samples) with the
    # model before saving the result
    record_beats(len(res["streams"]) * len(data["ok_x"]))
    if stall_in == "none" and stall_out == "none":
        n = len(data["interval"])
        assert res["cycles_per_pixel"] == pytest.approx(data["interval"][:n - 1].mean())
        print(f"forest {which} walkers={walkers} lanes={lanes}: "
              f"{res['cycles_per_pixel']:.2f} cycles/pixel")
    return res["cycles_per_pixel"]


@pytest.mark.parametrize("stall_in,stall_out", STALL_CASES)
@pytest.mark.parametrize("walkers,lanes", SETTINGS, ids=SETTING_IDS)
def test_forest_small(stall_in, stall_out, walkers, lanes):
    run_stream_forest("small", walkers, lanes, stall_in, stall_out)


@pytest.mark.parametrize("stall_in,stall_out", STALL_CASES)
@pytest.mark.parametrize("walkers,lanes", [(1, 1), pytest.param(2, 1, marks=pytest.mark.slow),
                                           pytest.param(2, 3, marks=pytest.mark.slow)],
                         ids=["w1-l1", "w2-l1", "w2-l3"])
def test_forest_default(stall_in, stall_out, walkers, lanes):
    cpp = run_stream_forest("default", walkers, lanes, stall_in, stall_out)
    if (walkers, lanes) == (2, 3) and stall_in == stall_out == "none":
        assert cpp <= forest_worst_case(DEFAULT.max_depth, walkers, lanes)[0]


@pytest.mark.parametrize("walkers,lanes", SETTINGS, ids=SETTING_IDS)
def test_forest_rewrite(walkers, lanes):
    """Replace one tree through the write port; outputs then match the model with the
    new tree in every lane (every copy of its memory written; on a copy with two walkers
    the write shares the second walker's port)."""
    cfg, qf, fx, fy, okx, oky = forest_set("small")
    rng = np.random.default_rng(99)
    other = random_qforest(cfg, rng)
    t = 2
    new = QuantForest(*(a.copy() for a in (qf.feature, qf.threshold, qf.left, qf.right,
                                            qf.leaf, qf.n_nodes)), cfg)
    for name in ("feature", "threshold", "left", "right", "leaf"):
        getattr(new, name)[t] = getattr(other, name)[0]
    new.n_nodes[t] = other.n_nodes[0]
    data = stream_data(cfg, qf, fx, fy, okx, oky, "random", "random", walkers=walkers,
                       lanes=lanes)
    vx2, vy2, i2, l2 = expected(cfg, new, fx, fy, walkers, lanes)
    assert not np.array_equal(vx2, data["vx"])
    data.update(wr_tree=t, wr_words=np.array(new.words()[t], np.int64), vx2=vx2, vy2=vy2,
                interval2=i2, latency2=l2)
    run_stream_forest("small", walkers, lanes, "random", "random",
                      testcase="forest_rewrite", data=data)


def _lint_cases():
    """Every setting on the small forest; on the full one the two extremes (one walker in
    one lane, the fast build's two walkers in three lanes) in ``make test``, the rest
    in ``make regress``."""
    for which in ("small", "default"):
        for (w, n), i in zip(SETTINGS, SETTING_IDS):
            quick = which == "small" or (w, n) in (SETTINGS[0], SETTINGS[-1])
            yield pytest.param(which, w, n, id=f"{i}-{which}",
                               marks=() if quick else pytest.mark.slow)


@pytest.mark.parametrize("which,walkers,lanes", list(_lint_cases()))
def test_forest_lint(which, walkers, lanes):
    runner.lint(forest_dut(which, walkers, lanes), name=build_name(which, walkers, lanes))


def test_worst_case_cycles():
    """Full configuration (20 trees, depth 11): a walk 2 * 11 + 3 = 25 cycles."""
    cfg = DEFAULT
    d = np.full((cfg.n_trees, 1), cfg.max_depth)
    assert [int(v[0]) for v in forest_cycles(d, d)] == [4 * cfg.max_depth + 7,
                                                        4 * cfg.max_depth + 8] == [51, 52]
    assert [int(v[0]) for v in forest_cycles(d, d, walkers=2)] == [26, 27]
    assert forest_worst_case(cfg.max_depth, 1, 1) == (51, 52)
    assert forest_worst_case(cfg.max_depth, 2, 1) == (26, 27)
    assert forest_worst_case(cfg.max_depth, 2, 3) == (26 / 3, 27)
    # three lanes: three pixels per 26 cycles, each 27 cycles from input to output
    d = np.full((cfg.n_trees, 30), cfg.max_depth)
    interval, latency = forest_cycles(d, d, walkers=2, lanes=3)
    assert np.array_equal(interval, np.tile([1, 1, 24], 10)) and (latency == 27).all()


def test_forest_cycles_one_lane():
    """With one lane the schedule is a pixel at a time: interval T + 1, latency T + 2."""
    cfg, qf, fx, fy, *_ = small_set()
    _, dx = qf.traverse(fx)
    _, dy = qf.traverse(fy)
    for walkers in (1, 2):
        t = ((2 * dx.max(0) + 3) + (2 * dy.max(0) + 3) if walkers == 1 else
             2 * np.maximum(dx.max(0), dy.max(0)) + 3)
        interval, latency = forest_cycles(dx, dy, walkers)
        assert np.array_equal(interval, t + 1) and np.array_equal(latency, t + 2)


@pytest.mark.parametrize("walkers,lanes", SETTINGS, ids=SETTING_IDS)
def test_forest_schedule_amaranth(walkers, lanes):
    """Outputs, every input and output transfer cycle as :func:`forest_cycles` on random
    trees of the small configuration (amaranth.sim, no stalls)."""
    cfg, qf, fx, fy, *_ = small_set()
    n = 120
    vx, vy, interval, latency = expected(cfg, qf, fx[:n], fy[:n], walkers, lanes)
    got = run_forest(cfg, qf, fx[:n], fy[:n], walkers, lanes)
    assert np.array_equal(got[:, 0], vx) and np.array_equal(got[:, 1], vy)
    record_beats(len(got))
    t_in, t_out = run_forest.cycles
    assert np.array_equal(np.diff(t_in), interval[:-1])
    assert np.array_equal(t_out - t_in, latency)


def test_forest_worst_case_throughput():
    """The fast build's setting on the full configuration (20 trees, depth 11) with
    every walk at the full depth: steady state three pixels per 25 cycles, as
    :func:`forest_worst_case` and ``make stages`` say, within the fast build's budget
    (amaranth.sim)."""
    from tauflow.tools import stages
    from tauflow.rtl.pipeline import BUILDS
    cfg = DEFAULT
    b = BUILDS["fast"]
    walkers, lanes = b.walkers, b.lanes
    qf = chain_qforest(cfg)
    rng = np.random.default_rng(3)
    n = 60
    fx, fy = random_features(cfg, qf, rng, n), random_features(cfg, qf, rng, n)
    vx, vy, interval, latency = expected(cfg, qf, fx, fy, walkers, lanes)
    _, depth = qf.traverse(fx)
    assert (depth == cfg.max_depth).all()
    got = run_forest(cfg, qf, fx, fy, walkers, lanes)
    assert np.array_equal(got[:, 0], vx) and np.array_equal(got[:, 1], vy)
    record_beats(len(got))
    t_in, t_out = run_forest.cycles
    assert np.array_equal(np.diff(t_in), interval[:-1])
    assert np.array_equal(t_out - t_in, latency)
    steady = (t_in[-1] - t_in[lanes - 1]) / (n - lanes)
    cpp, lat = forest_worst_case(cfg.max_depth, walkers, lanes)
    print(f"forest worst case, walkers={walkers} lanes={lanes}: {steady:.2f} cycles/pixel")
    assert steady == pytest.approx(cpp) and latency.max() == lat
    row = next(r for r in stages.table(cfg, 640, 480, "fast") if r["stage"].startswith("forest"))
    assert row["cycles"] == round(cpp, 2)
    banks = b.forest_banks
    assert row["bits"] == Forest.memory_bits(cfg, walkers=walkers, lanes=lanes,
                                             banks=banks) == \
        3 * banks * Forest.memory_bits(cfg)


def test_stages_fast_build_meets_budget(capsys):
    """``make stages``: every named build meets its cycles-per-pixel budget."""
    from tauflow.rtl.pipeline import BUILDS
    from tauflow.tools import stages
    assert stages.main([]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if " build (" in ln]
    assert len(lines) == len(BUILDS) == 3
    assert all("meets the budget" in ln and "MISSES" not in ln for ln in lines)
