# amaranth: UnusedElaboratable=no
# (Amaranth reads that option on line 1 only: a constructor-error test leaves a component unelaborated.)
"""Spatial energy stage, both forms (rtl/spatial_energy.py, register windows; and
rtl/folded.py, memory windows walked one element a cycle) against
tauflow.model.fixed.spatial_energy, bit for bit, borders included.

Two tiers: amaranth.sim on tiny frames of the small configuration, and cocotb +
Verilator (``runner.run_stream``) on the emitted Verilog: the small configuration on
small frames with the default bank and a faster one, and the full configuration on a
tiny frame, each under no, periodic and seeded random stalls on input and output, two
consecutive frames per run: uniform random temporal codes over the whole
``cfg.fx.temporal`` range (with saturating blocks), and the temporal codes of a
translating Middlebury crop.  Every output beat (energies and framing) is compared with
the model.
"""

from __future__ import annotations

import math


import numpy as np
import pytest

from tauflow.model import fixed, fixedpoint
from tauflow.model.config import DEFAULT, small_config
from tauflow.rtl.bram import slices
from tauflow.rtl.layouts import energy_layout, shape_of, temporal_layout
from tauflow.rtl.folded import (FoldedFilter, FoldedSpatialEnergy, combine_period,
                                combine_plan, spatial_stage)
from tauflow.rtl.spatial_energy import SpatialEnergy, _signals, gabor_plan, gabor_terms
from tauflow.sim import runner

import rtl_bench
from conftest import record_beats, record_count
from helpers import random_temporal, real_temporal, temporal_columns
from rtl_bench import STALL_PARAMS

CONFIGS = {"small": small_config(), "default": DEFAULT}


def expected(re, im, cfg):
    """Model energies ``(ex, ey)``, each ``(n, n_features, H, W)``."""
    out = [fixed.spatial_energy(re[k], im[k], cfg) for k in range(len(re))]
    return np.stack([o[0] for o in out]), np.stack([o[1] for o in out])


def check(out: dict, re, im, cfg):
    ex, ey = expected(re, im, cfg)
    n, nf, h, w = ex.shape
    cols = temporal_columns(re, im)
    want = {"ex": ex.transpose(0, 2, 3, 1).reshape(-1, nf),
            "ey": ey.transpose(0, 2, 3, 1).reshape(-1, nf),
            "sof": cols["sof"], "eol": cols["eol"]}
    record_count(len(out["sof"]), n * h * w)
    assert len(out["sof"]) == n * h * w
    bad = np.zeros(n * h * w, bool)
    for k, v in want.items():
        g = np.asarray(out[k])
        bad |= (g != v) if g.ndim == 1 else (g != v).any(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        f, rem = divmod(k, h * w)
        record_beats(bad.size, n_differing=bad.sum())
        raise AssertionError(
            f"{bad.sum()} of {bad.size} beats differ; first frame {f} (y={rem // w}, "
            f"x={rem % w}): got ex={np.asarray(out['ex'])[k].tolist()} "
            f"ey={np.asarray(out['ey'])[k].tolist()} sof={out['sof'][k]} "
            f"eol={out['eol'][k]}; model ex={want['ex'][k].tolist()} "
            f"ey={want['ey'][k].tolist()}")
    record_beats(bad.size)


def test_schedule():
    assert len(gabor_terms(DEFAULT)) == 2584      # 2 x 4 x (8 x 82 + 41) less zero taps
    assert SpatialEnergy.cycles_per_pixel(cfg=DEFAULT) == 58 <= 65
    assert SpatialEnergy.multipliers_of(cfg=DEFAULT) == 110
    assert SpatialEnergy.multipliers_of(cfg=DEFAULT, cycles=60) == 106
    assert SpatialEnergy.cycles_per_pixel(cfg=DEFAULT, cycles=8) == 8
    assert SpatialEnergy.cycles_per_pixel(cfg=DEFAULT, cycles=1) == 1
    # 40 lines x 320 columns x 17 signals x (12-bit temporal + 13-bit Gauss words)
    assert SpatialEnergy.memory_bits(cfg=DEFAULT, width=320) == 40 * 320 * 17 * (12 + 13)
    for cfg in CONFIGS.values():
        for cyc in (1, 2, 3, 7, 60):
            n, lanes, sq_lanes, sq_slots = gabor_plan(cfg, cyc)
            assert n <= max(cyc, 1) or n == len(gabor_terms(cfg))
            assert [t for la in lanes for t in la] == gabor_terms(cfg)
            assert all(len(la) <= n for la in lanes) and sq_slots <= n


# --- amaranth.sim ----------------------------------------------------------------------

def run_amaranth(dut, re, im, *, stall="none", seed=0, drain=200):
    from tauflow.sim.payload import Codec
    cin = Codec(temporal_layout(dut._cfg))
    beats = [cin.unpack(v) for v in cin.pack_columns(**temporal_columns(re, im))]
    got, cycles = rtl_bench.run_stream(dut, beats, len(beats), stall_in=stall,
                                       stall_out=stall, seed=seed, drain=drain)
    return rtl_bench.as_columns(got), cycles


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("cycles", [1, 2, 5, 60])
def test_spatial_amaranth_small(stall, cycles):
    cfg = small_config()
    h, w = 5, 6
    re, im = random_temporal(cfg, 2, h, w, seed=cycles)
    out, _ = run_amaranth(SpatialEnergy(cfg=cfg, width=w, height=h, cycles=cycles),
                          re, im, stall=stall, seed=3)
    check(out, re, im, cfg)


def test_spatial_amaranth_frame_smaller_than_window():
    cfg = small_config()          # 9 taps on a 3 x 4 frame: every output sees padding
    re, im = random_temporal(cfg, 2, 3, 4, seed=8)
    out, _ = run_amaranth(SpatialEnergy(cfg=cfg, width=4, height=3, cycles=3), re, im)
    check(out, re, im, cfg)


# --- cocotb + Verilator ----------------------------------------------------------------

def run_cocotb(config, width, height, cycles, stall, re, im, *, seed=1, cls=SpatialEnergy):
    cfg = CONFIGS[config]
    dut = cls(cfg=cfg, width=width, height=height, cycles=cycles)
    cyc = dut.cycles
    tag = "folded" if cls is FoldedSpatialEnergy else "spatial"
    res = runner.run_stream(dut, name=f"{tag}-{config}-{width}x{height}-c{cycles}",
                            layout_in=temporal_layout(cfg), layout_out=energy_layout(cfg),
                            inputs=temporal_columns(re, im), stall_in=stall, stall_out=stall,
                            seed=seed, scale=math.ceil(cyc),
                            timeout_cycles=math.ceil(20 * cyc * (re[:, 0].size
                                                                 + 2 * cfg.ns * width)) + 5000)
    check(res.out, re, im, cfg)
    return res, cyc


# The full configuration: about a minute per run to elaborate and emit its Verilog (the
# build hash), 7 CPU minutes to build it once.
_SLOW = pytest.mark.slow
SETS = [  # (config, width, height, cycles)
    pytest.param("small", 12, 8, 60, id="small-12x8-c60"),
    # (the amaranth tier runs this form at 1, 2 and 5 cycles in make test)
    pytest.param("small", 16, 10, 4, id="small-16x10-c4", marks=_SLOW),
    pytest.param("default", 6, 4, 58, id="default-6x4-c58", marks=_SLOW),
]


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("config,width,height,cycles", SETS)
def test_spatial_cocotb_random(config, width, height, cycles, stall):
    cfg = CONFIGS[config]
    re, im = random_temporal(cfg, 2, height, width, seed=11)
    res, cyc = run_cocotb(config, width, height, cycles, stall, re, im)
    if stall == "none":
        r = cfg.ns // 2
        n = re[:, 0].size
        cpp = (int(res.cycles_out[-1]) - int(res.cycles_in[0]) + 1) / n
        # cyc per pixel, plus the line windows' fill and drain: r lines per frame
        bound = cyc * (1 + (r + 2) / height) + 50 / width
        print(f"spatial {config} {width}x{height} cycles={cycles}: {cpp:.2f} cycles/pixel "
              f"(bound {bound:.2f})")
        assert cpp <= bound
        if height > r and width > r:
            h, w = height, width
            t_in = res.cycles_in.reshape(-1, h, w)
            t_out = res.cycles_out.reshape(-1, h, w)
            lat = t_out[:, :h - r, :w - r] - t_in[:, r:, r:]
            print(f"latency after input (y + r, x + r): {lat.min()} .. {lat.max()} cycles")


@pytest.mark.parametrize("config,width,height,cycles", [SETS[0], SETS[1], SETS[2]])
def test_spatial_cocotb_real(config, width, height, cycles):
    cfg = CONFIGS[config]
    re, im = real_temporal(cfg, 2, height, width)
    run_cocotb(config, width, height, cycles, "random", re, im, seed=4)


@pytest.mark.parametrize("config,cycles", [("small", 60), ("small", 1),
                                           pytest.param("default", 58, marks=_SLOW)])
def test_spatial_lint(config, cycles):
    runner.lint(SpatialEnergy(cfg=CONFIGS[config], width=12, height=8, cycles=cycles),
                name=f"spatial-{config}-c{cycles}")


# --- the folded stage -------------------------------------------------------------------

def test_folded_schedule():
    cfg = DEFAULT                                    # 17 signals, 4 fS, 9 x 4 groups
    assert spatial_stage(cfg, 44) is FoldedSpatialEnergy
    assert spatial_stage(cfg, 40, "parallel") is SpatialEnergy
    assert spatial_stage(cfg, 11) is FoldedSpatialEnergy
    with pytest.raises(ValueError):
        spatial_stage(cfg, 44, "parallel")
    assert FoldedSpatialEnergy.cycles_per_pixel(cfg=cfg, cycles=44) == 44
    assert FoldedSpatialEnergy.cycles_per_pixel(cfg=cfg, cycles=0) == cfg.ns == 41
    # 44 cycles: lanes of 9 groups (4 x 9 + 7 = 43 <= 44), 4 lanes; 41: 8 groups, 5 lanes
    assert combine_plan(cfg, 44) == (4, 9) and combine_plan(cfg, 41) == (5, 8)
    # per channel 17 Gauss + 17 x 4 Gabor + the lanes' squarers
    assert FoldedSpatialEnergy.multipliers_of(cfg=cfg, cycles=44) == 2 * (17 + 68 + 4)
    # a line memory (41 lines) and a row memory (41 elements) per channel
    assert FoldedSpatialEnergy.memory_bits(cfg=cfg, width=320) == 41 * 321 * 17 * (12 + 13)
    small = small_config()                           # 9 taps, 5 signals, 3 x 2 groups
    assert combine_period(small, 9) == 11            # one group a lane: 4 + 7 cycles
    assert FoldedSpatialEnergy.cycles_per_pixel(cfg=small, cycles=0) == 11
    with pytest.raises(ValueError, match="axis"):
        FoldedFilter(cfg=small, axis="z", kind="gauss", code=16, width=4, height=4)


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("cycles", [0, 14])
def test_folded_amaranth_small(stall, cycles):
    cfg = small_config()
    h, w = 5, 6
    re, im = random_temporal(cfg, 3, h, w, seed=20 + cycles)
    out, _ = run_amaranth(FoldedSpatialEnergy(cfg=cfg, width=w, height=h, cycles=cycles),
                          re, im, stall=stall, seed=5, drain=600)
    check(out, re, im, cfg)


def test_folded_amaranth_banked_line_memory():
    """Line memories more than one block RAM deep (9 lines of 128 elements: banks of
    1024 temporal words, rtl/bram.py), both channels, under random stalls."""
    cfg, w, h = small_config(), 128, 3
    elem = _signals(cfg)[1] * shape_of(cfg.fx.temporal).width
    assert len(slices(elem, cfg.ns * w)) == 1 and cfg.ns * w > slices(elem, cfg.ns * w)[0][1]
    re, im = random_temporal(cfg, 2, h, w, seed=9)
    out, _ = run_amaranth(FoldedSpatialEnergy(cfg=cfg, width=w, height=h), re, im,
                          stall="random", seed=4, drain=600)
    check(out, re, im, cfg)


@pytest.mark.parametrize("w,h", [(4, 3), (3, 12), (12, 2)])
def test_folded_amaranth_frame_smaller_than_window(w, h):
    cfg = small_config()          # 9 taps: every output sees padding on the short axis
    re, im = random_temporal(cfg, 3, h, w, seed=8)
    out, _ = run_amaranth(FoldedSpatialEnergy(cfg=cfg, width=w, height=h), re, im,
                          stall="random", seed=2, drain=600)
    check(out, re, im, cfg)


# --- folded lanes: below ns cycles per pixel -----------------------------------------

@pytest.mark.parametrize("axis", ["x", "y"])
def test_gauss_shared_multipliers(axis):
    """Two signals on one multiplier, one cycle apart (period ns + 1): the same outputs
    as one multiplier each, under random stalls."""
    cfg, w, h = small_config(), 7, 5
    n = _signals(cfg)[1]
    rng = np.random.default_rng(1)
    t = cfg.fx.temporal
    beats = [{"data": [int(v) for v in rng.integers(t.min, t.max + 1, n)],
              "sof": int(k % (w * h) == 0), "eol": int(k % w == w - 1)}
             for k in range(2 * w * h)]
    outs = []
    for share in (False, True):
        dut = FoldedFilter(cfg=cfg, axis=axis, kind="gauss", code=shape_of(cfg.fx.temporal),
                           width=w, height=h, share=share)
        assert dut.period == cfg.ns + share
        got, _ = rtl_bench.run_stream(dut, beats, len(beats), stall_in="random",
                                      stall_out="random", seed=3, drain=100)
        outs.append([g["data"] for g in got])
    assert outs[0] == outs[1]
    # and the Gauss of the model along the axis (zero outside the frame)
    x = np.array([b["data"] for b in beats[:w * h]], dtype=np.int64).reshape(h, w, n)
    g, r = fixed.taps(cfg).gauss.astype(np.int64), cfg.ns // 2
    pad = np.pad(x, ((r, r), (0, 0), (0, 0)) if axis == "y" else ((0, 0), (r, r), (0, 0)))
    acc = np.zeros_like(x)
    for k in range(cfg.ns):
        acc += g[k] * (pad[k:k + h] if axis == "y" else pad[:, k:k + w])
    want = fixed.saturate(fixed.round_shift(acc, fixed.shifts(cfg)["spatial_mid"]),
                          cfg.fx.spatial_mid)
    assert outs[1][:w * h] == want.reshape(w * h, n).tolist()


def test_laned_schedule():
    cfg = DEFAULT
    # 11 cycles: 4 lanes of the 42-cycle period (ns + 1: Gauss signals in pairs on one
    # multiplier; combiners of 8 groups, 5 lanes: 4 x 8 + 7 = 39), 10.5 cycles per pixel
    assert FoldedSpatialEnergy.period_of(cfg=cfg, cycles=11) == 42
    assert FoldedSpatialEnergy.cycles_per_pixel(cfg=cfg, cycles=11) == 10.5
    assert FoldedSpatialEnergy.multipliers_of(cfg=cfg, cycles=11) == 2 * 4 * (9 + 68 + 5)
    # the line memories are split between the lanes, the row memories copied
    assert FoldedSpatialEnergy.memory_bits(cfg=cfg, width=640, cycles=11) == (
        (41 * 640 + 4 * (41 + 7)) * 17 * (12 + 13))
    with pytest.raises(ValueError, match="divide"):
        FoldedSpatialEnergy(cfg=cfg, width=642, height=8, cycles=11)


LANED = [  # small configuration: period 11; cycles -> lanes
    pytest.param(6, 8, 5, id="2lanes-8x5"),
    pytest.param(3, 12, 6, id="4lanes-12x6"),
    pytest.param(3, 4, 3, id="4lanes-4x3"),     # every output sees padding
    pytest.param(3, 12, 2, id="4lanes-12x2"),
]


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("cycles,w,h", LANED)
def test_laned_amaranth_small(stall, cycles, w, h):
    cfg = small_config()
    re, im = random_temporal(cfg, 3, h, w, seed=30 + cycles + w)
    out, _ = run_amaranth(FoldedSpatialEnergy(cfg=cfg, width=w, height=h, cycles=cycles),
                          re, im, stall=stall, seed=7, drain=800)
    check(out, re, im, cfg)


def test_laned_amaranth_throughput():
    """Four lanes, small configuration, no stalls: a frame every ``period / lanes``
    cycles per pixel and a little."""
    cfg, w, h = small_config(), 16, 12
    dut = FoldedSpatialEnergy(cfg=cfg, width=w, height=h, cycles=3)
    re, im = random_temporal(cfg, 4, h, w, seed=40)
    out, _ = run_amaranth(dut, re, im, drain=800)
    check(out, re, im, cfg)
    ends = rtl_bench.run_stream.last_cycles[1].reshape(4, -1)[:, -1]
    per_frame = np.diff(ends) / (w * h)
    print(f"laned spatial, small config {w}x{h}: stage {dut.cycles} cycles/pixel, "
          f"measured {per_frame.round(3).tolist()} per frame")
    assert (per_frame <= dut.cycles * 1.1).all()


FOLDED_SETS = [  # (config, width, height, cycles): the full configuration builds in ~1 min
    pytest.param("small", 12, 8, 0, id="small-12x8"),
    pytest.param("default", 6, 4, 44, id="default-6x4-c44"),
    pytest.param("small", 12, 8, 3, id="small-12x8-4lanes", marks=_SLOW),
    pytest.param("default", 8, 4, 11, id="default-8x4-4lanes", marks=_SLOW),
]


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("config,width,height,cycles", FOLDED_SETS)
def test_folded_cocotb_random(config, width, height, cycles, stall):
    cfg = CONFIGS[config]
    re, im = random_temporal(cfg, 2, height, width, seed=12)
    run_cocotb(config, width, height, cycles, stall, re, im, cls=FoldedSpatialEnergy)


@pytest.mark.parametrize("config,width,height,cycles", FOLDED_SETS)
def test_folded_cocotb_real(config, width, height, cycles):
    cfg = CONFIGS[config]
    re, im = real_temporal(cfg, 2, height, width)
    run_cocotb(config, width, height, cycles, "random", re, im, seed=6, cls=FoldedSpatialEnergy)


@_SLOW
def test_folded_cocotb_throughput():
    """Three frames of the full configuration, 48 x 30, no stalls: a frame every
    ``cycles * W * H`` cycles plus a little (the frame edge costs nothing: the next
    frame's first rows are written while the last rows of this one are read)."""
    cfg, w, h = DEFAULT, 48, 30
    re, im = random_temporal(cfg, 3, h, w, seed=13)
    res, cyc = run_cocotb("default", w, h, 44, "none", re, im, cls=FoldedSpatialEnergy)
    last = res.cycles_out.reshape(3, -1)[:, -1].astype(np.int64)
    per_frame = np.diff(last) / (w * h)
    print(f"folded spatial, default config {w}x{h}: {per_frame.round(2).tolist()} cycles/pixel "
          f"per frame (stage {cyc})")
    assert (per_frame <= cyc * 1.02).all()


@pytest.mark.parametrize("config", ["small", "default"])
def test_folded_lint(config):
    runner.lint(FoldedSpatialEnergy(cfg=CONFIGS[config], width=12, height=8, cycles=44),
                name=f"folded-{config}")


def limit_temporal(cfg, h: int, w: int):
    """Two frames of temporal codes that drive the spatial Gabor outputs to both ends of
    ``fx.spatial``: frame ``s`` holds, in every row, the sign pattern of frequency ``s``'s
    Gabor taps at the format's extremes (``re`` with ``gabor_re``, ``im`` against
    ``gabor_im``) around the left quarter and its negation around the right quarter."""
    tp, t = fixed.taps(cfg), cfg.fx.temporal
    F, r = len(cfg.ft_pos), cfg.ns // 2
    re = np.zeros((2, F, h, w), np.int64)
    im = np.zeros((2, F, h, w), np.int64)
    for k in range(2):
        s = k % len(cfg.fs)
        for half, x0 in ((1, r), (-1, w - 1 - r)):
            for dx in range(-r, r + 1):
                a = half * np.sign(tp.gabor_re[s, dx + r] + 0.5)
                b = -half * np.sign(tp.gabor_im[s, dx + r] + 0.5)
                re[k, :, :, x0 + dx] = t.max if a > 0 else t.min
                im[k, 1:, :, x0 + dx] = t.max if b > 0 else t.min
    return re, im


@pytest.mark.parametrize("form", ["spatial", "folded"])
def test_spatial_amaranth_limits(form):
    """Full swing (``tauflow fixed bounds``: the Gabor sums saturate): the model's
    rounded Gabor sums pass both ends of ``fx.spatial``, so its energies hold clamped
    values from both limits; both forms give them bit for bit under random stalls."""
    cfg = small_config()
    h, w = cfg.ns + 2, 2 * cfg.ns + 2
    re, im = limit_temporal(cfg, h, w)
    trace = {}
    for k in range(len(re)):
        fixed.spatial_energy(re[k], im[k], cfg, trace=trace)
    lo, hi = trace["spatial Gabor sum of two products"]
    s, fmt = fixed.shifts(cfg)["spatial"], cfg.fx.spatial
    assert fixedpoint.round_shift(lo, s) < fmt.min and fixedpoint.round_shift(hi, s) > fmt.max
    dut = (SpatialEnergy(cfg=cfg, width=w, height=h, cycles=5) if form == "spatial" else
           FoldedSpatialEnergy(cfg=cfg, width=w, height=h, cycles=0))
    out, _ = run_amaranth(dut, re, im, stall="random", seed=7, drain=600)
    check(out, re, im, cfg)


@pytest.mark.parametrize("name", list(CONFIGS))
def test_energy_terms_are_the_models(name):
    """The one description of the energy terms both spatial forms build from
    (rtl/energy_terms.py) gives the fixed-point model's energies (model.fixed._energies)
    from random products, saturating ones included, feature by feature; and an fT = 0
    group's values are an fT >= 1 group's +fT values with its imaginary products zero
    (the folded combiners compute every group so)."""
    from tauflow.rtl import energy_terms as et
    cfg = CONFIGS[name]
    fx, sh = cfg.fx, fixed.shifts(cfg)["spatial"]
    rng = np.random.default_rng(7)
    lim = 1 << (fx.spatial.width + sh + 1)            # past the saturation limits
    seen = set()
    for f, s in et.groups(cfg):
        ops = [rng.integers(-lim, lim, 200) for _ in et.PARTS]
        if f == 0:
            ops[et.IR] = ops[et.II] = np.zeros(200, np.int64)
        plus, minus = fixed._energies(*ops, cfg)
        want = {+1: plus, -1: minus}

        def energy(re, im):
            out = [fixedpoint.saturate(fixedpoint.round_shift(et.combine(t, ops), sh),
                                       fx.spatial) for t in (re, im)]
            return out[0] ** 2 + out[1] ** 2

        vals = et.group_values(f)
        assert [v[0] for v in vals] == ([+1] if f == 0 else [+1, -1])
        for sign, re, im in vals:
            assert np.array_equal(energy(re, im), want[sign]), (f, s, sign)
            seen.add(et.feature_index(cfg, f, s, sign))
        if f == 0:
            _, re1, im1 = et.group_values(1)[0]
            assert np.array_equal(energy(re1, im1), plus)
    assert seen == set(range(cfg.n_features))
