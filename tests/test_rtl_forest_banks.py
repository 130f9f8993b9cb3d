"""Double-buffered node memories and the level bound of the forest stage (issue 8).

A forest written through the write port while pixels stream takes effect at the pixel
the ``bank`` input switches at, never earlier or later, in every lane: each pixel is
checked against the model with the forest of its bank (``QuantForest.traverse``,
averaged as ``FixedModel.speed_codes``), with the stage's exact cycle counts.  The
scenario: forest A (configuration) streams from bank 0 while forest B is written into
bank 1; at pixel ``K1`` the pixels switch to bank 1; once no pixel walks bank 0 any more
(``bank_busy``), forest C is written into bank 0, and at ``K2`` the pixels switch back.
A corrupt forest (a root pointing to itself, a root pointing past the tree) loaded at
run time gives leaf 0 for those trees, raises ``overrun`` and the stream goes on, one
output beat per input beat, no walk longer than the deepest valid one.

Two tiers: amaranth.sim (no stalls, exact schedule) and cocotb + Verilator
(``sim/test_forest.py``'s ``forest_banks``, no / periodic / random stalls).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from amaranth.sim import Simulator

from tauflow.model.config import DEFAULT
from tauflow.model.fixed import average_terms
from tauflow.model.fixedpoint import saturate, shift_add
from tauflow.model.nodemem import QuantForest
from tauflow.rtl.forest import Forest
from tauflow.rtl.tree_engine import TreeEngine, node_depth
from tauflow.sim import runner

from conftest import record_beats, record_count
from helpers import (SETTING_IDS, SETTINGS, STALL_CASES, forest_cycles, random_qforest,
                     small_set)

#: Cycles between two ``wr_en`` of the test writers: the fastest the write port allows
#: (and the AXI4-Lite register block gives), and one slower, alternating (amaranth.sim) or
#: at random (cocotb), so writes meet the walkers' fetch cycles in both parities.
WRITE_GAPS = (2, 3)


def build_name(walkers: int, lanes: int, banks: int = 2) -> str:
    return f"forest-small-w{walkers}-b{banks}" + ("" if lanes == 1 else f"-l{lanes}")


# --- test data -----------------------------------------------------------------------

def tree_words(qf: QuantForest):
    """``(tree, addr, word)`` of every node of every tree: what a host writes."""
    return [(t, a, w) for t, words in enumerate(qf.words()) for a, w in enumerate(words)]


def corrupt(cfg, qf: QuantForest):
    """The words of two corrupt trees and the model's equivalent forest.

    Every word of both trees is a split on feature 0 at threshold 0, so no walk ever
    meets a leaf: the left child is the next word (past the last, word 0 of the bank),
    the right child word 0 (tree 1) or ``2**node_addr_bits - 1`` (tree 2: word
    ``node_depth - 1`` of the bank, beyond every valid tree, where the zero word is
    the same split).  Both walks loop until the level bound cuts them: leaf 0 after
    ``max_depth`` splits, as the model's walk of a one-node self-loop (its depth
    clipped, :func:`schedule`).  ``writes[0]`` and ``writes[1]`` are the two trees'
    root words."""
    fx = cfg.fx
    a = fx.node_addr_bits
    far = (1 << a) - 1
    assert int(qf.n_nodes.max()) < node_depth(cfg)
    loop, past = 0, far
    writes = ([(1, 0, loop), (2, 0, past)]
              + [(1, i, loop) for i in range(1, int(qf.n_nodes[1]))]
              + [(2, i, past) for i in range(1, int(qf.n_nodes[2]))])
    model = QuantForest(*(x.copy() for x in (qf.feature, qf.threshold, qf.left, qf.right,
                                             qf.leaf, qf.n_nodes)), cfg)
    for t in (1, 2):
        model.feature[t] = -1
        model.leaf[t] = 0
        model.feature[t, 0] = 0
        model.threshold[t, 0] = 0
        model.left[t, 0] = model.right[t, 0] = 0
    return writes, model


def schedule(cfg, forests, which, fx, fy, walkers, lanes):
    """Expected ``vx``, ``vy`` and the exact ``interval``, ``latency`` of each pixel,
    pixel ``k`` walking ``forests[which[k]]``.  A walk the level bound cuts has
    ``max_depth`` splits (the model counts one more for a loop, and its leaf is 0)."""
    terms = average_terms(cfg)
    lx, dx, ly, dy = [], [], [], []
    for qf in forests:
        a, b = qf.traverse(fx)
        c, d = qf.traverse(fy)
        lx.append(a), dx.append(np.minimum(b, cfg.max_depth))
        ly.append(c), dy.append(np.minimum(d, cfg.max_depth))
    k = np.arange(len(which))
    pick = lambda arrs: np.stack(arrs)[which, :, k].T       # noqa: E731  (T, n)
    vx = saturate(shift_add(pick(lx).sum(axis=0), terms), cfg.fx.flow)
    vy = saturate(shift_add(pick(ly).sum(axis=0), terms), cfg.fx.flow)
    interval, latency = forest_cycles(pick(dx), pick(dy), walkers, lanes)
    return vx, vy, interval, latency


def _switch_pixel(accept, after, vals, a, b, start=1):
    """First pixel ``k >= start`` accepted at cycle ``after`` or later where forests
    ``a`` and ``b`` give other outputs for pixels ``k - 1`` and ``k`` (so a switch one
    pixel early or late shows)."""
    diff = (vals[a][0] != vals[b][0]) | (vals[a][1] != vals[b][1])
    for k in range(max(start, 1), len(accept)):
        if accept[k] >= after and diff[k - 1] and diff[k]:
            return k
    raise AssertionError("not enough pixels for the scenario")


def scenario(walkers, lanes, *, bad=False):
    """Pixels, banks, the writers' phases and the expected results (see the module
    docstring).  ``K1``, ``K2`` are chosen from the no-stall schedule so that each
    phase has ended (at the slowest write rate, plus the write port's 3 cycles) before
    the pixel that switches to its bank; a test checks it did."""
    cfg, qa, fx, fy, okx, oky = small_set()
    if bad:
        wb, qb = corrupt(cfg, qa)
        forests, writes = [qa, qb], [wb]
    else:
        qb = random_qforest(cfg, np.random.default_rng(11))
        qc = random_qforest(cfg, np.random.default_rng(12))
        forests, writes = [qa, qb, qc], [tree_words(qb), tree_words(qc)]
    n = len(fx)
    vals = [schedule(cfg, [f], np.zeros(n, int), fx, fy, walkers, lanes)[:2]
            for f in forests]
    slow = max(WRITE_GAPS)
    which = np.zeros(n, int)
    _, _, interval, latency = schedule(cfg, forests, which, fx, fy, walkers, lanes)
    accept = np.concatenate([[0], np.cumsum(interval)])
    k1 = _switch_pixel(accept, slow * len(writes[0]) + 8, vals, 0, 1)
    which[k1:] = 1
    phases = [{"bank": 1, "after": 0, "wait_free": 0, "deadline": k1}]
    if not bad:
        _, _, interval, latency = schedule(cfg, forests, which, fx, fy, walkers, lanes)
        accept = np.concatenate([[0], np.cumsum(interval)])
        start2 = accept[k1] + latency.max() + 2
        k2 = _switch_pixel(accept, start2 + slow * len(writes[1]) + 8, vals, 1, 2,
                           start=k1 + 1)
        which[k2:] = 2
        phases.append({"bank": 0, "after": k1 + 1, "wait_free": 1, "deadline": k2})
    n = min(n, phases[-1]["deadline"] + 3 * lanes + 20)
    which = which[:n]
    fx, fy, okx, oky = fx[:n], fy[:n], okx[:n], oky[:n]
    vx, vy, interval, latency = schedule(cfg, forests, which, fx, fy, walkers, lanes)
    bank = np.array([p["bank"] for p in [{"bank": 0}] + phases])[which]
    return {"cfg": cfg, "qf": qa, "fx": fx, "fy": fy, "okx": okx, "oky": oky,
            "bank": bank, "phases": phases, "writes": writes, "vx": vx, "vy": vy,
            "interval": interval, "latency": latency, "overrun": int(bad)}


# --- amaranth.sim --------------------------------------------------------------------

def run_banked(sc, walkers, lanes):
    """The scenario on the Forest (``banks=2``) under amaranth.sim, no stalls: outputs,
    transfer cycles, the cycle each writer phase ended, ``overrun`` before and after."""
    cfg, fx, fy = sc["cfg"], sc["fx"], sc["fy"]
    dut = Forest(cfg, sc["qf"], walkers=walkers, lanes=lanes, banks=2)
    n = len(fx)
    got, t_in, t_out, done = [], [], [], []
    overrun = []

    # Each testbench counts the clock edges since time 0 itself: transfer and write
    # cycles then compare directly (edge c ends cycle c - 1).
    async def source(ctx):
        clock = 0
        for k in range(n):
            ctx.set(dut.i.payload, {"feat_x": [int(v) for v in fx[k]],
                                    "feat_y": [int(v) for v in fy[k]],
                                    "ok_x": int(sc["okx"][k]), "ok_y": int(sc["oky"][k]),
                                    "sof": int(k == 0), "eol": 0})
            ctx.set(dut.bank, int(sc["bank"][k]))
            ctx.set(dut.i.valid, 1)
            while True:
                _, _, ready = await ctx.tick().sample(dut.i.ready)
                clock += 1
                if ready:
                    break
            t_in.append(clock)
        ctx.set(dut.i.valid, 0)

    async def writer(ctx):
        clock = gaps = 0
        for p, words in zip(sc["phases"], sc["writes"]):
            while len(t_in) < p["after"]:
                await ctx.tick()
                clock += 1
            if p["wait_free"]:
                while ctx.get(dut.bank_busy) >> p["bank"] & 1:
                    await ctx.tick()
                    clock += 1
            ctx.set(dut.wr_bank, p["bank"])
            for t, a, w in words:
                ctx.set(dut.wr_tree, t)
                ctx.set(dut.wr_addr, a)
                ctx.set(dut.wr_data, w)
                ctx.set(dut.wr_en, 1)
                await ctx.tick()
                clock += 1
                end = clock
                ctx.set(dut.wr_en, 0)
                gap = WRITE_GAPS[gaps % 2] - 1
                await ctx.tick().repeat(gap)
                clock += gap
                gaps += 1
            done.append(end)

    async def sink(ctx):
        clock = 0
        ctx.set(dut.o.ready, 1)
        overrun.append(ctx.get(dut.overrun))
        while len(got) < n:
            _, _, valid, p = await ctx.tick().sample(dut.o.valid, dut.o.payload)
            clock += 1
            if valid:
                got.append((p.vx, p.vy, p.ok_x, p.ok_y))
                t_out.append(clock)
        await ctx.tick().repeat(2 * max(WRITE_GAPS) + 4)
        overrun.append(ctx.get(dut.overrun))
        overrun.append(ctx.get(dut.bank_busy))

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    for bench in (source, writer, sink):
        sim.add_testbench(bench)
    sim.run()
    return np.array(got), np.array(t_in), np.array(t_out), done, overrun


def check_banked(sc, got, t_in, t_out, done):
    record_count(len(got), len(sc["fx"]))
    assert len(got) == len(sc["fx"])
    for p, end in zip(sc["phases"], done):
        # the last word is in the memory from cycle end + 2 (3 if delayed a cycle)
        assert t_in[p["deadline"]] >= end + 3, "scenario: a write phase ended too late"
    bad = np.flatnonzero((got[:, 0] != sc["vx"]) | (got[:, 1] != sc["vy"]))
    assert not len(bad), f"{len(bad)} outputs differ, first at pixels {bad[:5]}"
    assert np.array_equal(got[:, 2], sc["okx"]) and np.array_equal(got[:, 3], sc["oky"])
    record_beats(len(got))
    assert np.array_equal(np.diff(t_in), sc["interval"][:-1])
    assert np.array_equal(t_out - t_in, sc["latency"])


@pytest.mark.parametrize("walkers,lanes", SETTINGS, ids=SETTING_IDS)
def test_bank_switch_amaranth(walkers, lanes):
    """B written into bank 1 while A streams from bank 0, the switch at K1; C written
    into bank 0 once it is free, the switch back at K2: every pixel the model's with
    its bank's forest, every transfer on the exact schedule (writes never delay a walk)."""
    sc = scenario(walkers, lanes)
    got, t_in, t_out, done, overrun = run_banked(sc, walkers, lanes)
    check_banked(sc, got, t_in, t_out, done)
    assert overrun == [0, 0, 0]


@pytest.mark.parametrize("walkers,lanes", SETTINGS, ids=SETTING_IDS)
def test_overrun_amaranth(walkers, lanes):
    """Corrupt roots written into bank 1 while streaming, switched to at K1: the stream
    goes on (one output per input, exact schedule: the cut walks take 2 max_depth + 3
    cycles), those trees give leaf 0, and ``overrun`` rises and stays."""
    sc = scenario(walkers, lanes, bad=True)
    got, t_in, t_out, done, overrun = run_banked(sc, walkers, lanes)
    check_banked(sc, got, t_in, t_out, done)
    assert overrun == [0, 1, 0]


def run_engine_banked(cfg, words, samples, walkers, writes):
    """TreeEngine (``banks=2``) under amaranth.sim: walker ``w`` walks ``samples[w]``
    (``(bank, features)`` pairs) back to back while ``writes`` (``(bank, addr, word)``)
    go in every other cycle; leaf, cycles of each walk and ``overrun``."""
    dut = TreeEngine(cfg, words=words, walkers=walkers, banks=2)
    out = [[] for _ in range(walkers)]

    def bench(w):
        async def run(ctx):
            for bank, x in samples[w]:
                ctx.set(dut.features[w], [int(v) for v in x])
                ctx.set(dut.bank[w], bank)
                ctx.set(dut.start[w], 1)
                await ctx.tick()
                ctx.set(dut.start[w], 0)
                cycles = 1
                while ctx.get(dut.busy[w]):
                    await ctx.tick()
                    cycles += 1
                out[w].append((ctx.get(dut.leaf[w]), cycles))
        return run

    async def writer(ctx):
        for bank, a, word in writes:
            ctx.set(dut.wr_bank, bank)
            ctx.set(dut.wr_addr, a)
            ctx.set(dut.wr_data, word)
            ctx.set(dut.wr_en, 1)
            await ctx.tick()
            ctx.set(dut.wr_en, 0)
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    for w in range(walkers):
        sim.add_testbench(bench(w))
    sim.add_testbench(writer)
    state = {}

    async def final(ctx):
        # after the writes and every walk (each at most 2 max_depth + 3 cycles, then a
        # cycle to the next start)
        longest = max(len(s) for s in samples) * (2 * cfg.max_depth + 4)
        await ctx.tick().repeat(max(4 * len(writes), longest) + 10)
        state["overrun"] = ctx.get(dut.overrun)
    sim.add_testbench(final)
    sim.run()
    return [np.array(o).reshape(-1, 2) for o in out], state["overrun"]


@pytest.mark.parametrize("walkers", [1, 2, 3])
def test_engine_banks(walkers):
    """Each walk reads the bank it started with: bank 0 holds tree A (configuration),
    bank 1 gets tree B written word by word while the walkers run (on the shared port
    between their fetches); walks of bank 1 begin once B is in.  Exact 2 d + 3 cycles,
    no overrun."""
    cfg, qa, fx, fy, _, _ = small_set()
    qb = random_qforest(cfg, np.random.default_rng(11))
    t = 1
    wa, wb = qa.words()[t], qb.words()[t]
    x = np.concatenate([fx, fy])
    m = len(x) // walkers
    pre = len(wb) + 2           # walks of bank 0 while B goes in: each 2 cycles at least
    samples, want = [], []
    for w in range(walkers):
        xs = x[w * m:(w + 1) * m]
        la, da = qa.traverse(xs)
        lb, db = qb.traverse(xs)
        bank = (np.arange(m) > pre).astype(int)
        samples.append(list(zip(bank.tolist(), xs)))
        want.append((np.where(bank, lb[t], la[t]), 2 * np.where(bank, db[t], da[t]) + 3))
    res, overrun = run_engine_banked(cfg, wa, samples, walkers,
                                     [(1, a, v) for a, v in enumerate(wb)])
    for r, (leaf, cycles) in zip(res, want):
        assert np.array_equal(r[:, 0], leaf) and np.array_equal(r[:, 1], cycles)
    assert overrun == 0


@pytest.mark.parametrize("walkers", [1, 2])
def test_engine_level_bound(walkers):
    """A root pointing to itself (bank 0, at configuration) and one pointing past the
    tree (bank 1, written): each walk ends after max_depth + 1 compares, 2 max_depth + 3
    cycles, leaf 0, ``overrun`` set; a valid tree gives no overrun (the other tests)."""
    cfg, qa, fx, fy, _, _ = small_set()
    writes, _ = corrupt(cfg, qa)
    loop, past = writes[0][2], writes[1][2]
    x = fx[:20]
    samples = [[(k % 2, v) for k, v in enumerate(x)] for _ in range(walkers)]
    res, overrun = run_engine_banked(cfg, [loop], samples, walkers, [(1, 0, past)])
    for r in res:
        assert (r[:, 0] == 0).all() and (r[:, 1] == 2 * cfg.max_depth + 3).all()
    assert overrun == 1


def test_memory_bits():
    """Two banks: twice the node memory of every copy; one bank as before."""
    cfg = DEFAULT
    one = Forest.memory_bits(cfg)
    assert one == cfg.n_trees * 1024 * (8 + 13 + 10)
    assert Forest.memory_bits(cfg, banks=2) == 2 * one
    assert Forest.memory_bits(cfg, walkers=2, lanes=3, banks=2) == 6 * one
    assert TreeEngine.memory_bits(cfg, 3, banks=2) == 2 * TreeEngine.memory_bits(cfg, 3)


# --- cocotb + Verilator ------------------------------------------------------------------

def cocotb_data(sc, stall_in, stall_out, seed=1):
    d = {"config": sc["cfg"].describe(), "feat_x": sc["fx"], "feat_y": sc["fy"],
         "ok_x": sc["okx"].astype(np.int64), "ok_y": sc["oky"].astype(np.int64),
         "vx": sc["vx"], "vy": sc["vy"], "interval": sc["interval"],
         "latency": sc["latency"], "bank": sc["bank"].astype(np.int64),
         "phases": sc["phases"], "overrun": sc["overrun"], "write_gaps": list(WRITE_GAPS),
         "stall_in": stall_in, "stall_out": stall_out, "seed": seed,
         "stall_scale": max(1, int(sc["interval"].mean()))}
    for p, words in enumerate(sc["writes"]):
        d[f"wr_{p}"] = np.array(words, np.int64).reshape(-1, 3)
    return d


def run_cocotb_banked(sc, walkers, lanes, stall_in, stall_out):
    data = cocotb_data(sc, stall_in, stall_out)
    out = runner.run(Forest(sc["cfg"], sc["qf"], walkers=walkers, lanes=lanes, banks=2),
                     name=build_name(walkers, lanes), test_module="test_forest",
                     testcase="forest_banks", data=data)
    res = json.loads((out / "result.json").read_text())
    # sim/test_forest.py compared every output with the model before saving the result
    record_beats(len(res["streams"]) * len(data["ok_x"]))
    return res


@pytest.mark.parametrize("stall_in,stall_out", STALL_CASES)
@pytest.mark.parametrize("walkers,lanes", SETTINGS, ids=SETTING_IDS)
def test_bank_switch_cocotb(stall_in, stall_out, walkers, lanes):
    """The bank-switch scenario on the emitted Verilog (``bank`` driven with each
    beat), every output the model's with its bank's forest; exact cycles without
    stalls."""
    run_cocotb_banked(scenario(walkers, lanes), walkers, lanes, stall_in, stall_out)


@pytest.mark.parametrize("walkers,lanes", [(1, 1), (2, 3)], ids=["w1-l1", "w2-l3"])
def test_overrun_cocotb(walkers, lanes):
    """The corrupt-forest scenario on the emitted Verilog under random stalls: no hang,
    leaf 0 for the corrupt trees, ``overrun`` set."""
    run_cocotb_banked(scenario(walkers, lanes, bad=True), walkers, lanes, "random",
                      "random")


@pytest.mark.parametrize("walkers,lanes", SETTINGS, ids=SETTING_IDS)
def test_lint_banks(walkers, lanes):
    cfg, qf, *_ = small_set()
    runner.lint(Forest(cfg, qf, walkers=walkers, lanes=lanes, banks=2),
                name=build_name(walkers, lanes))
