"""Features stage (rtl/features.py) against tauflow.model.fixed.features and
FixedModel.inputs, bit for bit.

Two tiers: amaranth.sim on a few beats of the small configuration (normalized +
opponent, raw, cross-channel), and cocotb + Verilator (``runner.run_stream``) on the
emitted Verilog: the small and the full configuration, under no, periodic and seeded
random stalls on input and output.  Inputs: energies of random temporal codes (full
range) and of a translating Middlebury crop (``fixed.spatial_energy``), and random
energy codes spread over every bit length (the leading-one detector's whole range,
zero and the format's maximum included).
"""

from __future__ import annotations


import random

import numpy as np
import pytest
from amaranth.sim import Simulator

from tauflow.model import fixed
from tauflow.model.config import DEFAULT, small_config
from tauflow.rtl.features import Features, features_plan
from tauflow.rtl.layouts import energy_layout, forest_in_layout
from tauflow.sim import runner

import rtl_bench
from conftest import record_beats, record_count
from helpers import random_temporal, real_temporal
from rtl_bench import STALL_PARAMS

CONFIGS = {"small": small_config(), "default": DEFAULT,
           "small-raw": small_config(feature="raw"),
           "small-paper": small_config(feature="raw", opponent=False),
           "small-cross": small_config(cross_channel=True)}


def random_energies(cfg, n: int, seed: int) -> np.ndarray:
    """``(n, 2, n_features)`` codes: log-uniform over the bit lengths of the energy
    format, with zeros, ones and the maximum in places; the first beats all zero, all
    maximum, and just below / at the energy threshold."""
    rng = np.random.default_rng(seed)
    ef = fixed.energy_format(cfg)
    bits = rng.integers(0, ef.width + 1, size=(n, 2, cfg.n_features))
    e = (rng.integers(0, 1 << 62, size=bits.shape) >> (62 - bits)).astype(np.int64)
    e[rng.random(e.shape) < 0.05] = ef.max
    e[0] = 0
    e[1] = ef.max
    thr = fixed.energy_threshold_code(cfg)
    e[2] = 0
    e[2, :, 0] = thr - 1
    e[3] = 0
    e[3, 0, 0], e[3, 1, -1] = thr, thr + 1
    return e


def spatial_energies(cfg, re, im) -> np.ndarray:
    """``(pixels, 2, n_features)`` model energies of temporal codes ``(n, F, H, W)``."""
    out = []
    for k in range(len(re)):
        ex, ey = fixed.spatial_energy(re[k], im[k], cfg)
        out.append(np.stack([ex.reshape(cfg.n_features, -1).T,
                             ey.reshape(cfg.n_features, -1).T], axis=1))
    return np.concatenate(out)


def expected(e: np.ndarray, cfg):
    """``feat_x``, ``feat_y``, ``ok_x``, ``ok_y`` of energies ``(n, 2, n_features)``."""
    fx_, tx = fixed.features(e[:, 0].T, cfg)
    fy_, ty = fixed.features(e[:, 1].T, cfg)
    if cfg.cross_channel:
        fx_, fy_ = np.concatenate([fx_, fy_], axis=-1), np.concatenate([fy_, fx_], axis=-1)
    thr = fixed.energy_threshold_code(cfg)
    return {"feat_x": fx_, "feat_y": fy_, "ok_x": (tx >= thr).astype(np.int64),
            "ok_y": (ty >= thr).astype(np.int64)}


def columns(e: np.ndarray, w: int = 4):
    n = len(e)
    x = np.arange(n) % w
    return {"ex": e[:, 0], "ey": e[:, 1], "sof": (np.arange(n) % (4 * w) == 0).astype(int),
            "eol": (x == w - 1).astype(int)}


def check(out: dict, e, cfg):
    want = expected(e, cfg)
    cols = columns(e)
    want["sof"], want["eol"] = cols["sof"], cols["eol"]
    record_count(len(out["sof"]), len(e))
    assert len(out["sof"]) == len(e)
    bad = np.zeros(len(e), bool)
    for k, v in want.items():
        g = np.asarray(out[k])
        bad |= (g != v) if g.ndim == 1 else (g != v).any(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        got = {f: np.asarray(out[f])[k].tolist() for f in want}
        exp = {f: np.asarray(want[f])[k].tolist() for f in want}
        record_beats(bad.size, n_differing=bad.sum())
        raise AssertionError(f"{bad.sum()} of {bad.size} beats differ; first beat {k}: "
                             f"got {got}, model {exp}, energies {e[k].tolist()}")
    record_beats(bad.size)


def test_plan():
    assert features_plan(DEFAULT, 60)[0] == 46 and len(features_plan(DEFAULT, 60)[1]) == 3
    assert features_plan(DEFAULT, 1)[0] == 10          # 136 units: 8 tree levels + 2
    for cfg in CONFIGS.values():
        for cyc in (1, 2, 5, 60):
            n, lanes = features_plan(cfg, cyc)
            assert [t for la in lanes for t in la] == [(c, e) for c in range(2)
                                                       for e in range(cfg.n_features)]
            assert all(len(la) <= n for la in lanes)


def test_leading_one_log_matches_model():
    """The log units alone: every bit length, through a one-lane stage."""
    cfg = small_config()
    ef = fixed.energy_format(cfg)
    vals = [0, 1, 2, 3] + [(1 << b) + d for b in range(2, ef.width) for d in (-1, 0, 1)]
    vals = [v for v in vals if v <= ef.max] + [ef.max]
    nf = cfg.n_features
    k = -(-len(vals) // nf)
    e = np.zeros((k, 2, nf), np.int64)
    flat = np.array(vals + [0] * (k * nf - len(vals)))
    e[:, 0] = flat.reshape(k, nf)
    e[:, 1] = flat[::-1].reshape(k, nf)
    out = run_amaranth(Features(cfg=cfg, cycles=60), e)
    check(out, e, cfg)


# --- amaranth.sim ----------------------------------------------------------------------

def run_amaranth(dut, e, *, stall="none", seed=0, drain=100):
    from tauflow.sim.payload import Codec
    cin = Codec(energy_layout(dut._cfg))
    beats = [cin.unpack(v) for v in cin.pack_columns(**columns(e))]
    got, _ = rtl_bench.run_stream(dut, beats, len(beats), stall_in=stall, stall_out=stall,
                                  seed=seed, drain=drain)
    return rtl_bench.as_columns(got)


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("config", ["small", "small-raw", "small-paper", "small-cross"])
@pytest.mark.parametrize("cycles", [1, 3, 60])
def test_features_amaranth(config, cycles, stall):
    cfg = CONFIGS[config]
    e = random_energies(cfg, 12, seed=cycles)
    out = run_amaranth(Features(cfg=cfg, cycles=cycles), e, stall=stall, seed=2)
    check(out, e, cfg)


@pytest.mark.parametrize("config", ["small", "small-raw"])
@pytest.mark.parametrize("cycles", [1, 3, 60])
def test_features_amaranth_latency(config, cycles):
    """Without stalls every pixel's output is valid :attr:`Features.latency` cycles after
    its input transfer, as documented."""
    cfg = CONFIGS[config]
    e = random_energies(cfg, 6, seed=cycles)
    dut = Features(cfg=cfg, cycles=cycles)
    check(run_amaranth(dut, e), e, cfg)
    t_in, t_out = rtl_bench.run_stream.last_cycles
    assert (t_out - t_in == dut.latency).all(), (t_out - t_in, dut.latency)


def test_features_amaranth_spatial_energies():
    cfg = small_config()
    re, im = random_temporal(cfg, 1, 4, 5, seed=3)
    e = spatial_energies(cfg, re, im)
    check(run_amaranth(Features(cfg=cfg, cycles=5), e, stall="random", seed=1), e, cfg)


# --- cocotb + Verilator ----------------------------------------------------------------

def run_cocotb(config, cycles, stall, e, *, seed=1):
    cfg = CONFIGS[config]
    dut = Features(cfg=cfg, cycles=cycles)
    res = runner.run_stream(dut, name=f"features-{config}-c{cycles}",
                            layout_in=energy_layout(cfg), layout_out=forest_in_layout(cfg),
                            inputs=columns(e), stall_in=stall, stall_out=stall, seed=seed,
                            scale=dut.cycles,
                            const={"threshold": fixed.energy_threshold_code(cfg)})
    check(res.out, e, cfg)
    return res, dut.cycles


SETS = [pytest.param("small", 60, id="small-c60"),
        pytest.param("small", 2, id="small-c2"),
        pytest.param("default", 60, id="default-c60")]


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("config,cycles", SETS)
def test_features_cocotb_random(config, cycles, stall):
    cfg = CONFIGS[config]
    e = random_energies(cfg, 40, seed=5)
    re, im = random_temporal(cfg, 1, 3, 4, seed=6)
    e = np.concatenate([e, spatial_energies(cfg, re, im)])
    res, cyc = run_cocotb(config, cycles, stall, e)
    if stall == "none":
        cpp = (int(res.cycles_out[-1]) - int(res.cycles_in[0]) + 1) / len(e)
        lat = res.latency
        print(f"features {config} cycles={cycles}: {cpp:.2f} cycles/pixel, "
              f"latency {lat.min()} .. {lat.max()}")
        assert cpp <= cyc + 20 / len(e) * cyc


@pytest.mark.parametrize("config,cycles", SETS)
def test_features_cocotb_real(config, cycles):
    cfg = CONFIGS[config]
    re, im = real_temporal(cfg, 1, 4, 6)
    run_cocotb(config, cycles, "random", spatial_energies(cfg, re, im), seed=4)


@pytest.mark.parametrize("config,cycles", [("small", 60), ("small", 1), ("default", 60),
                                           ("small-raw", 3), ("small-cross", 3)])
def test_features_lint(config, cycles):
    runner.lint(Features(cfg=CONFIGS[config], cycles=cycles), name=f"features-{config}-c{cycles}")


def test_spatial_features_chain_amaranth():
    """Spatial energy -> features -> (the forest's input layout): the stages connect and
    the chain is bit exact with the model on a small frame."""
    from amaranth.hdl import Module
    from amaranth.lib import stream, wiring
    from amaranth.lib.wiring import In, Out

    from tauflow.rtl.layouts import temporal_layout
    from tauflow.rtl.spatial_energy import SpatialEnergy
    from helpers import temporal_columns

    cfg = small_config()
    h, w = 4, 5

    class Chain(wiring.Component):
        def __init__(self):
            self._cfg = cfg
            super().__init__({"i": In(stream.Signature(temporal_layout(cfg))),
                              "o": Out(stream.Signature(forest_in_layout(cfg)))})

        def elaborate(self, platform):
            m = Module()
            m.submodules.se = se = SpatialEnergy(cfg=cfg, width=w, height=h, cycles=5)
            m.submodules.ft = ft = Features(cfg=cfg, cycles=5)
            wiring.connect(m, wiring.flipped(self.i), se.i)
            wiring.connect(m, se.o, ft.i)
            wiring.connect(m, ft.o, wiring.flipped(self.o))
            return m

    re, im = random_temporal(cfg, 1, h, w, seed=12)
    e = spatial_energies(cfg, re, im)
    from tauflow.sim.payload import Codec
    cin = Codec(temporal_layout(cfg))
    beats = [cin.unpack(v) for v in cin.pack_columns(**temporal_columns(re, im))]
    dut = Chain()
    sim = Simulator(dut)
    sim.add_clock(1e-8)
    got = []

    async def source(ctx):
        for b in beats:
            ctx.set(dut.i.valid, 1)
            ctx.set(dut.i.payload, b)
            await ctx.tick().until(dut.i.ready)
        ctx.set(dut.i.valid, 0)

    async def sink(ctx):
        ctx.set(dut.o.ready, 1)
        n = 0
        while len(got) < len(beats):
            _, _, valid, p = await ctx.tick().sample(dut.o.valid, dut.o.payload)
            n += 1
            assert n < 100_000
            if valid:
                got.append(([int(v) for v in p.feat_x], [int(v) for v in p.feat_y],
                            int(p.ok_x), int(p.ok_y)))

    sim.add_testbench(source, background=True)
    sim.add_testbench(sink)
    sim.run()
    want = expected(e, cfg)
    for k, (fx_, fy_, ox, oy) in enumerate(got):
        assert fx_ == want["feat_x"][k].tolist() and fy_ == want["feat_y"][k].tolist()
        assert (ox, oy) == (want["ok_x"][k], want["ok_y"][k])
    record_beats(len(got))


@pytest.mark.parametrize("cycles", [60, 3, 1])
def test_threshold_taken_with_each_pixel(cycles):
    """The threshold port changes with every beat (here: set with the beat's payload);
    each pixel's ``ok`` uses the value the port had when that pixel was taken, even
    with several pixels in flight (amaranth.sim, output stalled at random)."""
    from tauflow.sim.payload import Codec
    cfg = CONFIGS["small"]
    e = random_energies(cfg, 40, seed=8)
    _, tx = fixed.features(e[:, 0].T, cfg)
    _, ty = fixed.features(e[:, 1].T, cfg)
    rng = np.random.default_rng(2)
    # Thresholds around the totals, so that both outcomes occur.
    thr = np.maximum(0, (np.concatenate([tx, ty]).max() * rng.random(len(e)))).astype(np.int64)
    dut = Features(cfg=cfg, cycles=cycles)
    cin = Codec(energy_layout(cfg))
    beats = [cin.unpack(v) for v in cin.pack_columns(**columns(e))]
    got = []

    async def source(ctx):
        for b, t in zip(beats, thr):
            ctx.set(dut.i.valid, 1)
            ctx.set(dut.i.payload, b)
            ctx.set(dut.threshold, int(t))
            await ctx.tick().until(dut.i.ready)
            ctx.set(dut.i.valid, 0)
            ctx.set(dut.threshold, 0)

    async def sink(ctx):
        r = random.Random(1)
        while len(got) < len(beats):
            ready = r.random() < 0.6
            ctx.set(dut.o.ready, ready)
            _, _, valid, p = await ctx.tick().sample(dut.o.valid, dut.o.payload)
            if valid and ready:
                got.append((int(p.ok_x), int(p.ok_y)))

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(source, background=True)
    sim.add_testbench(sink)
    sim.run()
    want = list(zip((tx >= thr).astype(int).tolist(), (ty >= thr).astype(int).tolist()))
    assert got == want
    record_beats(len(got))
    assert 0 < sum(g[0] for g in got) < len(got)
