# amaranth: UnusedElaboratable=no
# (Amaranth reads that option on line 1 only: constructor-error tests leave components unelaborated.)
"""Temporal Gabor stage (rtl/temporal_gabor.py, rtl/frame_history.py) against
tauflow.model.fixed.temporal, bit for bit.

Two tiers: amaranth.sim on tiny frames of the small configuration, and cocotb +
Verilator (``sim/test_temporal.py``) on the emitted Verilog: the small configuration
(nt 5) and the full one (nt 15, 9 frequencies) on small frames, with the default bank
(2 multipliers), an uneven bank and all products in parallel.  A run streams ``nt + 2``
or more frames of DoG codes: uniform random codes over the whole ``cfg.fx.dog`` range
(with the windows of extreme accumulator of every output), under no, periodic and
seeded random stalls on input and output; and the DoG of a translating Middlebury crop
under random stalls.  Every output beat's framing and ``full`` bit is checked, and once
``full`` its codes are compared with the model's on the window of the last ``nt``
frames; without stalls the exact latency and input interval are checked too.  The
full-configuration builds with 5 and 114 multipliers are ``slow`` (their Verilator
builds take one to four minutes here); amaranth.sim covers those banks in the fast tier.
"""

from __future__ import annotations

import json
import random

import numpy as np
import pytest
from amaranth.sim import Simulator

from tauflow.model import data, fixed, sequences
from tauflow.model.config import DEFAULT, small_config
from tauflow.rtl.frame_history import FrameHistory
from tauflow.rtl.temporal_gabor import TemporalGabor, temporal_schedule, temporal_terms
from tauflow.sim import runner

import rtl_bench
from rtl_bench import STALL_PARAMS
from conftest import record_beats, record_count

CONFIGS = {"small": small_config(), "default": DEFAULT}


def expected(dogs: np.ndarray, cfg):
    """Model outputs per input frame: ``(re, im, full)``, ``re`` / ``im`` of shape
    ``(frames, F, H, W)`` (zero where the window is not full)."""
    n, h, w = dogs.shape
    F = len(cfg.ft_pos)
    re = np.zeros((n, F, h, w), np.int64)
    im = np.zeros((n, F, h, w), np.int64)
    full = np.zeros(n, np.int64)
    for k in range(cfg.nt - 1, n):
        re[k], im[k] = fixed.temporal(dogs[k - cfg.nt + 1:k + 1], cfg)
        full[k] = 1
    return re, im, full


def random_dogs(cfg, n: int, h: int, w: int, seed: int) -> np.ndarray:
    """Uniform codes over the whole DoG range, with the extremes forced in places: rows
    1 and 2 end (last ``nt`` frames) on the windows of largest and smallest accumulator
    of each output in turn (the sign pattern of its taps), the last row alternates."""
    rng = np.random.default_rng(seed)
    lo, hi = cfg.fx.dog.min, cfg.fx.dog.max
    d = rng.integers(lo, hi + 1, size=(n, h, w))
    d[::3, 0, :] = hi
    d[1::3, 0, :] = lo
    d[:, -1, ::2] = np.where(np.arange(n)[:, None] % 2, lo, hi)
    tp = fixed.taps(cfg)
    q = np.concatenate([tp.temporal_re, tp.temporal_im])
    for x in range(w):
        sign = q[x % len(q)] >= 0
        d[n - cfg.nt:, 1, x] = np.where(sign, hi, lo)
        d[n - cfg.nt:, 2, x] = np.where(sign, lo, hi)
    return d


def real_dogs(cfg, n: int, h: int, w: int, image: str = "Grove") -> np.ndarray:
    """DoG codes of a Middlebury image translating by (1.5, -0.7) pixels/frame, the
    frames a ``h`` x ``w`` crop of the middle."""
    img = data.eval_image(image)
    seq = sequences.translation(img, 1.5, -0.7, n)
    y0, x0 = (img.shape[0] - h) // 2, (img.shape[1] - w) // 2
    return fixed.dog(seq.frames, cfg)[:, y0:y0 + h, x0:x0 + w]


def test_schedule():
    assert len(temporal_terms(DEFAULT)) == 114          # 128 less 14 zero taps
    assert sum(1 for _ in temporal_terms(small_config())) == 8
    assert TemporalGabor.cycles_per_pixel(cfg=DEFAULT) == 57 <= 65
    assert TemporalGabor.cycles_per_pixel(cfg=DEFAULT, mults=128) == 1
    assert TemporalGabor.cycles_per_pixel(cfg=small_config()) == 4
    for cfg in CONFIGS.values():
        for mults in (1, 2, 3, 5, 8, 200):
            cyc, lanes = temporal_schedule(cfg, mults)
            assert len(lanes) <= mults and all(len(la) <= cyc for la in lanes)
            assert [t for la in lanes for t in la] == temporal_terms(cfg)
    assert FrameHistory.memory_bits(cfg=DEFAULT, width=320, height=240) == 12_902_400


# --- amaranth.sim ----------------------------------------------------------------------

def windows(dogs, nt: int):
    """History-stream beats of ``dogs``: each pixel's ``nt``-frame window (zeros before
    the first frame) and ``full``."""
    n, h, w = dogs.shape
    pad = np.concatenate([np.zeros((nt - 1, h, w), np.int64), dogs])
    return [{"win": [int(v) for v in pad[f:f + nt, y, x]], "full": int(f >= nt - 1),
             "sof": int(y == 0 and x == 0), "eol": int(x == w - 1)}
            for f in range(n) for y in range(h) for x in range(w)]


def run_amaranth(dut, dogs, *, stall_in="none", stall_out="none", seed=0, drain=100,
                 external=False):
    """Stream ``dogs`` (frames, H, W) through ``dut`` (as history windows when
    ``external``); returns the output beats as dicts ``re``, ``im`` (lists), ``full``,
    ``sof``, ``eol``."""
    n, h, w = dogs.shape
    if external:
        beats = windows(dogs, dut._cfg.nt)
    else:
        beats = [{"dog": int(dogs[f, y, x]), "sof": int(y == 0 and x == 0),
                  "eol": int(x == w - 1)}
                 for f in range(n) for y in range(h) for x in range(w)]
    got, _ = rtl_bench.run_stream(dut, beats, len(beats), stall_in=stall_in,
                                  stall_out=stall_out, seed=seed, drain=drain)
    return got


def check(got, dogs, cfg):
    """Every beat's framing and ``full``; the codes of every full beat."""
    n, h, w = dogs.shape
    re, im, full = expected(dogs, cfg)
    record_count(len(got), dogs.size)
    assert len(got) == dogs.size
    bad = []
    for k, g in enumerate(got):
        f, rem = divmod(k, h * w)
        y, x = divmod(rem, w)
        want = {"full": int(full[f]), "sof": int(y == 0 and x == 0), "eol": int(x == w - 1)}
        if full[f]:
            want["re"], want["im"] = re[f, :, y, x].tolist(), im[f, :, y, x].tolist()
        else:
            want["re"], want["im"] = g["re"], g["im"]
        if g != want:
            bad.append((f, y, x, g, want))
    record_beats(len(got), n_differing=len(bad))
    assert not bad, f"{len(bad)} of {len(got)} beats differ; first {bad[0]}"


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("config", ["small", "default"])
def test_external_history_amaranth(config, stall):
    """``history="external"``: the same codes from windows given on the input (the
    frame store outside the stage, as with the DDR option)."""
    cfg = CONFIGS[config]
    dogs = random_dogs(cfg, cfg.nt + 2, 3, 4, seed=5)
    dut = TemporalGabor(cfg=cfg, width=4, height=3, history="external")
    check(run_amaranth(dut, dogs, stall_in=stall, stall_out=stall, seed=2, external=True),
          dogs, cfg)


def test_history_option_checked():
    with pytest.raises(ValueError, match="history must be"):
        TemporalGabor(cfg=small_config(), width=4, height=3, history="ddr")


@pytest.mark.parametrize("config", ["small", "default"])
def test_frame_history(config):
    """The window of each taken pixel (shown with ``valid`` 2 advancing cycles later,
    counted once) and its ``full`` bit, under a random enable and random gaps."""
    cfg = CONFIGS[config]
    h, w = 3, 2
    n = cfg.nt + 2
    words = random_dogs(cfg, n, h, w, seed=3).reshape(n, h * w)
    dut = FrameHistory(cfg=cfg, width=w, height=h)
    rng = random.Random(9)
    seen = []

    async def bench(ctx):
        taken = []      # pixel index (frame, pixel) of each take, in order
        k = 0
        while len(seen) < n * h * w:
            en = rng.random() < 0.7
            take = en and k < n * h * w and rng.random() < 0.6
            ctx.set(dut.en, en)
            ctx.set(dut.take, take)
            if take:
                ctx.set(dut.word, int(words[k // (h * w), k % (h * w)]))
            _, _, valid, window, full = await ctx.tick().sample(dut.valid, dut.window,
                                                                dut.full)
            if take:
                taken.append(divmod(k, h * w))
                k += 1
            if valid and en:
                f, px = taken[len(seen)]
                seen.append(((f, px), [int(v) for v in window], int(full)))
        ctx.set(dut.en, 0)

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()
    for (f, px), window, full in seen:
        assert full == int(f >= cfg.nt - 1)
        if full:
            assert window == words[f - cfg.nt + 1:f + 1, px].tolist(), (f, px)
        else:
            assert window[-1] == words[f, px]


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("mults", [1, 2, 3, 8])
def test_temporal_amaranth_small(stall, mults):
    cfg = small_config()
    h, w = 3, 4
    dogs = random_dogs(cfg, cfg.nt + 2, h, w, seed=mults)
    dut = TemporalGabor(cfg=cfg, width=w, height=h, mults=mults)
    got = run_amaranth(dut, dogs, stall_in=stall, stall_out=stall, seed=5)
    check(got, dogs, cfg)


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("mults", [2, 5, 128])
def test_temporal_amaranth_default(stall, mults):
    cfg = DEFAULT
    h, w = 3, 2
    dogs = random_dogs(cfg, cfg.nt + 2, h, w, seed=mults)
    dut = TemporalGabor(cfg=cfg, width=w, height=h, mults=mults)
    got = run_amaranth(dut, dogs, stall_in=stall, stall_out=stall, seed=6)
    check(got, dogs, cfg)


# --- cocotb + Verilator ----------------------------------------------------------------

def run_cocotb(config, width, height, mults, stall, dogs, *, seed=1):
    cfg = CONFIGS[config]
    re, im, full = expected(dogs, cfg)
    dut = TemporalGabor(cfg=cfg, width=width, height=height, mults=mults)
    cyc = dut.cycles
    n = dogs.size
    d = {"config": config, "dog": dogs.astype(np.int64), "re": re, "im": im, "full": full,
         "stall_in": stall, "stall_out": stall, "seed": seed, "stall_scale": cyc,
         "cycles": cyc, "latency": dut.latency,
         "timeout": 40 * (n * cyc + 1000), "drain": 4 * cyc + 100}
    rdir = runner.run(dut, name=f"temporal-{config}-{width}x{height}-m{mults}",
                      test_module="test_temporal", data=d)
    stats = json.loads((rdir / "stats.json").read_text())
    # sim/test_temporal.py compared every beat with the model before writing the stats
    record_beats(stats["pixels"])
    return stats


_SLOW = pytest.mark.slow  # Verilator builds of a minute or more on the 2-core machine
SETS = [  # (config, width, height, mults)
    pytest.param("small", 16, 12, 2, id="small-16x12-m2"),
    pytest.param("small", 24, 16, 8, id="small-24x16-m8"),
    pytest.param("default", 16, 12, 2, id="default-16x12-m2"),
    pytest.param("default", 16, 12, 5, id="default-16x12-m5", marks=_SLOW),
    pytest.param("default", 48, 32, 128, id="default-48x32-m128", marks=_SLOW),
]


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("config,width,height,mults", SETS)
def test_temporal_cocotb_random(config, width, height, mults, stall):
    cfg = CONFIGS[config]
    dogs = random_dogs(cfg, cfg.nt + 2, height, width, seed=11)
    stats = run_cocotb(config, width, height, mults, stall, dogs)
    if stall == "none":
        print(f"temporal {config} {width}x{height} mults={mults}: "
              f"{stats['cycles'] / stats['pixels']:.2f} cycles/pixel, "
              f"first output {stats['first_out']} cycles")


@pytest.mark.parametrize("config,width,height,mults", SETS)
def test_temporal_cocotb_real(config, width, height, mults):
    cfg = CONFIGS[config]
    dogs = real_dogs(cfg, cfg.nt + 3, height, width)
    run_cocotb(config, width, height, mults, "random", dogs, seed=4)


@pytest.mark.parametrize("config,mults", [("small", 2), ("small", 8), ("default", 2),
                                          ("default", 128)])
def test_temporal_lint(config, mults):
    runner.lint(TemporalGabor(cfg=CONFIGS[config], width=48, height=32, mults=mults),
                name=f"temporal-{config}-m{mults}")
