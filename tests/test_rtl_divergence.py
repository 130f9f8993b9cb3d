"""Divergence and smoothing stages (rtl/divergence.py, rtl/smooth.py) against
tauflow.model.fixed.divergence / smooth, bit for bit.

amaranth.sim on small frames (random flow, saturating and mostly invalid inputs, the
41 x 41 window on a frame smaller than it, latency, and the divergence -> smoothing ->
TTC chain), then cocotb + Verilator: the fixed model's flow of a looming Middlebury
sequence (shipped default forest) and random flow, two frames per run, under no,
periodic and seeded random stalls on input and output.  The data tests run at the
configured flow width (12 bits) and at 10 bits (``cfg.fx.flow`` and ``cfg.fx.leaf``
narrowed, the width sweep's candidate): every word of the stages follows from the
formats, and so does every test input range here.
"""

from __future__ import annotations

import numpy as np
import pytest

from tauflow.model import fixed
from tauflow.model.config import DEFAULT, small_config
from tauflow.rtl.divergence import Divergence
from tauflow.rtl.layouts import div2_layout, div_s_layout, flow_layout
from tauflow.rtl.smooth import Smooth
from tauflow.sim import runner
from tauflow.sim.payload import Codec

from conftest import record_beats
from helpers import div_set, flow_config, flow_set, random_flow
from rtl_bench import STALL_PARAMS, cycles_per_pixel, frame_beats, run_cocotb, run_stream

#: Flow (and leaf) widths the data tests run at: the configured one and a narrower one.
FLOW_BITS = [12, 10]


def div2_range(cfg) -> tuple[int, int]:
    """Extreme ``2 div`` codes of ``cfg.fx.flow``: ``+-2 (flow.max - flow.min)``."""
    fl = cfg.fx.flow
    return 2 * (fl.min - fl.max), 2 * (fl.max - fl.min)


def assert_fits(layout, beats):
    """Every beat is representable in ``layout`` (amaranth.sim would wrap it silently)."""
    codec = Codec(layout)
    for b in beats:
        codec.pack(b)


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("flow_bits", FLOW_BITS, ids=[f"flow{b}" for b in FLOW_BITS])
def test_divergence_random(flow_bits, stall):
    cfg = flow_config(small_config(), flow_bits)
    h, w = 6, 9
    vx, vy, ox, oy = random_flow(cfg, (2, h, w), seed=4)
    beats = frame_beats({"vx": vx, "vy": vy, "ok_x": ox, "ok_y": oy}, (h, w), 2)
    assert_fits(flow_layout(cfg), beats)
    div2, ok = zip(*(fixed.divergence(vx[f], vy[f], ox[f], oy[f]) for f in range(2)))
    want = frame_beats({"div2": np.stack(div2), "ok": np.stack(ok)}, (h, w), 2)
    assert_fits(div2_layout(cfg), want)
    assert max(abs(b["div2"]) for b in want) > div2_range(cfg)[1] // 2
    got, _ = run_stream(Divergence(cfg=cfg, width=w, height=h), beats, len(beats),
                        stall_in=stall, stall_out=stall, seed=6)
    assert got == want
    record_beats(len(got))


def smooth_inputs(cfg, shape, seed: int):
    """``(div2, ok)`` of random flow through the model's divergence, plus a frame of
    extreme values (saturation) and one mostly invalid."""
    n, h, w = shape
    vx, vy, ox, oy = random_flow(cfg, shape, seed, p_valid=0.97)
    div2, ok = map(np.stack, zip(*(fixed.divergence(vx[f], vy[f], ox[f], oy[f])
                                   for f in range(n))))
    return div2, ok


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("flow_bits", FLOW_BITS, ids=[f"flow{b}" for b in FLOW_BITS])
def test_smooth_random(flow_bits, stall):
    cfg = flow_config(small_config(), flow_bits)
    h, w = 12, 14
    div2, ok = smooth_inputs(cfg, (2, h, w), seed=8)
    # frame 0: raw random codes over the whole div2 range with random validity (at 12
    # bits this reaches the saturation of div_s)
    rng = np.random.default_rng(9)
    ok[0] = rng.random((h, w)) < 0.9
    lo, hi = div2_range(cfg)
    div2[0] = np.where(ok[0], rng.integers(lo, hi + 1, (h, w)), 0)
    beats = frame_beats({"div2": div2, "ok": ok}, (h, w), 2)
    assert_fits(div2_layout(cfg), beats)
    res = [fixed.smooth(div2[f], ok[f], cfg) for f in range(2)]
    want = frame_beats({"div_s": np.stack([r[0] for r in res]),
                        "valid": np.stack([r[1] for r in res])}, (h, w), 2)
    assert any(r[1].any() for r in res) and not all(r[1].all() for r in res)
    got, _ = run_stream(Smooth(cfg=cfg, width=w, height=h), beats, len(beats),
                        stall_in=stall, stall_out=stall, seed=10)
    assert got == want
    record_beats(len(got))


def test_smooth_amaranth_limits():
    """Full swing: the extreme ``2 div`` codes over whole windows, the left half of the
    frame at the largest, the right half at the smallest, every pixel valid; the model's
    smoothed divergence reaches both ends of ``fx.div`` (``tauflow fixed bounds``: it
    saturates), and the stage gives it bit for bit under random stalls.  12-bit flow:
    with 10 bits the largest ``2 div`` stays inside ``fx.div``."""
    cfg = flow_config(small_config(), 12)
    h, w = cfg.smooth + 2, 2 * cfg.smooth + 4
    lo, hi = div2_range(cfg)
    div2 = np.where(np.arange(w) < w // 2, hi, lo)[None, None].repeat(h, 1).astype(np.int64)
    ok = np.ones_like(div2, bool)
    div_s, valid = fixed.smooth(div2[0], ok[0], cfg)[:2]
    fmt = cfg.fx.div
    assert ((div_s == fmt.max) & valid).sum() >= 2 and ((div_s == fmt.min) & valid).sum() >= 2
    beats = frame_beats({"div2": div2, "ok": ok}, (h, w), 1)
    want = frame_beats({"div_s": div_s[None], "valid": valid[None]}, (h, w), 1)
    got, _ = run_stream(Smooth(cfg=cfg, width=w, height=h), beats, len(beats),
                        stall_in="random", stall_out="random", seed=11)
    assert got == want
    record_beats(len(got))


@pytest.mark.parametrize("stage", ["divergence", "smooth"])
def test_amaranth_latency(stage):
    """Without stalls the output of (y, x) trails the input of (y + r, x + r) by the
    documented minimum (one more where padding steps intervene: up to r)."""
    cfg = small_config()
    h, w = 12, 16
    rng = np.random.default_rng(5)
    if stage == "divergence":
        r, dut, lat0 = 1, Divergence(cfg=cfg, width=w, height=h), Divergence.LATENCY
        fields = {k: rng.integers(0, 2, (1, h, w)) for k in ("vx", "vy", "ok_x", "ok_y")}
    else:
        r, dut = cfg.smooth // 2, Smooth(cfg=cfg, width=w, height=h)
        lat0 = Smooth.min_latency(cfg)
        fields = {k: rng.integers(0, 2, (1, h, w)) for k in ("div2", "ok")}
    beats = frame_beats(fields, (h, w), 1)
    run_stream(dut, beats, len(beats))
    t_in, t_out = (t.reshape(h, w) for t in run_stream.last_cycles)
    lat = t_out[:h - r, :w - r] - t_in[r:, r:]
    assert lat.min() == lat0 and lat.max() <= lat0 + r


def test_smooth_amaranth_default_window_on_small_frame():
    """The full 41 x 41 window on a 10 x 12 frame: every count is below the quarter
    rule's limit, everything invalid, zeros out."""
    h, w = 10, 12
    div2, ok = smooth_inputs(DEFAULT, (1, h, w), seed=11)
    beats = frame_beats({"div2": div2, "ok": ok}, (h, w), 1)
    ds, valid, _, _ = fixed.smooth(div2[0], ok[0], DEFAULT)
    want = frame_beats({"div_s": ds[None], "valid": valid[None]}, (h, w), 1)
    got, _ = run_stream(Smooth(cfg=DEFAULT, width=w, height=h), beats, len(beats))
    assert got == want
    record_beats(len(got))


# --- cocotb + Verilator ----------------------------------------------------------------

CONFIGS = {"small": small_config(), "default": DEFAULT}


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("flow_bits", FLOW_BITS, ids=[f"flow{b}" for b in FLOW_BITS])
def test_divergence_cocotb(flow_bits, stall):
    h, w = 32, 48
    cfg = flow_config(DEFAULT, flow_bits)
    vx, vy, ox, oy = flow_set(h, w, flow_bits)
    div2, ok = div_set(h, w, flow_bits)
    assert ok[0].mean() > 0.5 and ok[1].any() and not ok[1].all()
    res = run_cocotb(
        Divergence(cfg=cfg, width=w, height=h), name=f"divergence-flow{flow_bits}-{w}x{h}",
        layout_in=flow_layout(cfg), layout_out=div2_layout(cfg),
        inputs={"vx": vx, "vy": vy, "ok_x": ox, "ok_y": oy},
        outputs={"div2": div2, "ok": ok}, stall=stall)
    if stall == "none":
        cpp = cycles_per_pixel(res)
        print(f"Divergence {w}x{h}: {cpp:.2f} cycles/pixel")
        assert cpp <= (h + 1) * (w + 1) / (h * w) + 0.05


SMOOTH_SETS = [("small", 40, 30), ("default", 96, 64)]


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("config,width,height", SMOOTH_SETS,
                         ids=[f"{c}-{w}x{h}" for c, w, h in SMOOTH_SETS])
@pytest.mark.parametrize("flow_bits", FLOW_BITS, ids=[f"flow{b}" for b in FLOW_BITS])
def test_smooth_cocotb(flow_bits, config, width, height, stall):
    cfg = flow_config(CONFIGS[config], flow_bits)
    div2, ok = div_set(height, width, flow_bits)
    res = [fixed.smooth(div2[f], ok[f], cfg) for f in range(2)]
    ds, valid = np.stack([r[0] for r in res]), np.stack([r[1] for r in res])
    assert valid[0].any() and not valid[0].all()
    r = cfg.smooth // 2
    res = run_cocotb(
        Smooth(cfg=cfg, width=width, height=height),
        name=f"smooth-{config}-flow{flow_bits}-{width}x{height}",
        layout_in=div2_layout(cfg), layout_out=div_s_layout(cfg),
        inputs={"div2": div2, "ok": ok}, outputs={"div_s": ds, "valid": valid},
        stall=stall)
    if stall == "none":
        cpp = cycles_per_pixel(res)
        print(f"Smooth {config} {width}x{height}: {cpp:.2f} cycles/pixel")
        assert cpp <= (height + r) * (width + 2 * r) / (height * width) + 0.05


@pytest.mark.parametrize("config", ["small", "default"])
def test_lint(config):
    cfg = CONFIGS[config]
    runner.lint(Divergence(cfg=cfg, width=96, height=64), name=f"divergence-{config}")
    runner.lint(Smooth(cfg=cfg, width=96, height=64), name=f"smooth-{config}")


@pytest.mark.parametrize("flow_bits", FLOW_BITS, ids=[f"flow{b}" for b in FLOW_BITS])
def test_chain_flow_to_ttc_amaranth(flow_bits):
    """Divergence -> Smooth -> TtcLut wired stream to stream, against the model's
    ``FixedModel.from_codes`` chain (``divergence``, ``smooth``, ``ttc_codes``)."""
    from amaranth.hdl import Module
    from amaranth.lib import stream, wiring
    from amaranth.lib.wiring import In, Out

    from tauflow.rtl.layouts import ttc_layout
    from tauflow.rtl.ttc_lut import TtcLut

    cfg = flow_config(small_config(), flow_bits)
    h, w = 14, 18

    class Chain(wiring.Component):
        def __init__(self):
            super().__init__({"i": In(stream.Signature(flow_layout(cfg))),
                              "o": Out(stream.Signature(ttc_layout(cfg)))})

        def elaborate(self, platform):
            m = Module()
            m.submodules.div = div = Divergence(cfg=cfg, width=w, height=h)
            m.submodules.smooth = sm = Smooth(cfg=cfg, width=w, height=h)
            m.submodules.ttc = ttc = TtcLut(cfg=cfg)
            wiring.connect(m, wiring.flipped(self.i), div.i)
            wiring.connect(m, div.o, sm.i)
            wiring.connect(m, sm.o, ttc.i)
            wiring.connect(m, ttc.o, wiring.flipped(self.o))
            return m

    vx, vy, ox, oy = random_flow(cfg, (2, h, w), seed=15, p_valid=0.98)
    # frame 0: divergence growing across the frame (TTC 5 s .. 0.5 s): div2 from 0 to
    # about 20 codes at 7 fractional bits of flow, scaled to the format's.
    xx = np.arange(w)[None, :].repeat(h, 0)
    noise = np.random.default_rng(3).integers(-1, 2, (2, h, w))
    scale = 2.0 ** (cfg.fx.flow.frac - 7)
    vx[0] = np.rint(5.0 * scale * xx**2 / w).astype(np.int64) + noise[0]
    vy[0] = noise[1]
    beats = frame_beats({"vx": vx, "vy": vy, "ok_x": ox, "ok_y": oy}, (h, w), 2)
    assert_fits(flow_layout(cfg), beats)
    codes = []
    for f in range(2):
        div2, ok = fixed.divergence(vx[f], vy[f], ox[f], oy[f])
        ds, valid, _, _ = fixed.smooth(div2, ok, cfg)
        codes.append(fixed.ttc_codes(ds, valid, cfg))
    codes = np.stack(codes)
    assert len(np.unique(codes)) > 5
    got, _ = run_stream(Chain(), beats, len(beats), stall_in="random", stall_out="random")
    assert got == frame_beats({"ttc": codes}, (h, w), 2)
    record_beats(len(got))
