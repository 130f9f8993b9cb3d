# amaranth: UnusedElaboratable=no
"""External-memory frame history (rtl/ddr_history.py, rtl/axi4.py) under cocotb +
Verilator on a cocotbext-axi ``AxiRam`` (``sim/test_ddr_history.py``).

Each run streams more than ``nt`` frames of uniform random DoG codes (the whole
``cfg.fx.dog`` range, extremes forced in places), so ``full`` turns on and the bank ring
wraps, and compares every output beat (the ``nt``-word window, ``full``, ``sof`` /
``eol``) exactly with the windows built here in numpy (words of frames before reset are
0; the RAM starts filled with random bytes); then, once ``busy`` is low, the memory
content of every bank.  Stalls: none, periodic and seeded random on input and output,
with the same pattern as pause generators on all five AXI channels of the RAM; the
master's AXI handshakes are checked throughout.  (A fast tier under amaranth.sim, with a
Python AXI memory whose writes land late, checks the read-after-write ordering that
``AxiRam``, landing writes at once, cannot show.)  Parameter sets: the small
configuration (nt 5) on 16 x 8 frames at 64, 32 and 128-bit data, 8 and 16-pixel
bursts, 2 and 3 slots, non-zero bases; one chunk per frame (16 x 1: each chunk's read
waits for the previous chunk's write response); 16-bit data (one word per beat); and
the default configuration (nt 15) on 16 x 4 frames at 64 and 128-bit data.  Injected
SLVERR responses on a read and on a write set ``error``.  Steady-state cycles per pixel
(no stalls) are measured and bounded.  (The first line silences Amaranth's
unused-elaboratable warning for the components whose constructor is expected to raise;
Amaranth reads it only on the first line.)
"""

from __future__ import annotations

import json
import random
from collections import deque

import numpy as np
import pytest
from amaranth.hdl import Shape
from amaranth.lib import wiring
from amaranth.sim import Simulator

from tauflow.model.config import DEFAULT, small_config
from tauflow.rtl.axi4 import Axi4Signature
from tauflow.rtl.ddr_history import DdrHistory
from tauflow.sim import runner

from conftest import record_beats, record_count
from rtl_bench import STALL_PARAMS

CONFIGS = {"small": small_config(), "default": DEFAULT}


def random_dogs(cfg, n: int, h: int, w: int, seed: int) -> np.ndarray:
    """Uniform codes over the whole DoG range; row 0 alternates the extremes frame by
    frame (sign extension of the 16-bit words)."""
    rng = np.random.default_rng(seed)
    lo, hi = cfg.fx.dog.min, cfg.fx.dog.max
    d = rng.integers(lo, hi + 1, size=(n, h, w))
    d[:, 0, :] = np.where((np.arange(n)[:, None] + np.arange(w)) % 2, lo, hi)
    return d


def expected(dogs: np.ndarray, cfg):
    """Every beat's window ``(N, nt)`` (oldest first, 0 for frames before reset) and
    ``full`` ``(N,)``."""
    n, h, w = dogs.shape
    nt = cfg.nt
    flat = dogs.reshape(n, h * w)
    win = np.zeros((n, h * w, nt), np.int64)
    for f in range(n):
        for j in range(nt):
            src = f - (nt - 1) + j
            if src >= 0:
                win[f, :, j] = flat[src]
    full = np.repeat((np.arange(n) >= nt - 1).astype(np.int64), h * w)
    return win.reshape(n * h * w, nt), full


# --- amaranth.sim ----------------------------------------------------------------------

def run_amaranth(dut, cfg, dogs, *, base, data_width, p_stall, seed, write_latency=12,
                 drain=60):
    """Stream ``dogs`` through ``dut`` under amaranth.sim with a Python AXI4 slave
    memory (random initial bytes): a read returns the memory as it was when its address
    was accepted, a write lands ``write_latency`` cycles after its last beat, when its
    response is sent, so a read issued before the write response of the same address
    sees the old words.  Every channel (and the
    streams) stalls with probability ``p_stall``.  Returns the output beats and the
    memory."""
    n, h, w = dogs.shape
    nb = data_width // 8
    beats = [{"dog": int(dogs[f, y, x]), "sof": int(y == 0 and x == 0),
              "eol": int(x == w - 1)} for f in range(n) for y in range(h) for x in range(w)]
    size = base + DdrHistory.memory_bytes(cfg=cfg, width=w, height=h)
    rng = random.Random(seed)
    mem = bytearray(rng.randbytes(size))
    axi = dut.m_axi
    got = []

    def go():
        return rng.random() >= p_stall

    async def source(ctx):
        for b in beats:
            while not go():
                await ctx.tick()
            ctx.set(dut.i.valid, 1)
            ctx.set(dut.i.payload, b)
            await ctx.tick().until(dut.i.ready)
            ctx.set(dut.i.valid, 0)

    async def sink(ctx):
        cycles = 0
        while len(got) < len(beats):
            ready = go()
            ctx.set(dut.o.ready, ready)
            _, _, valid, p = await ctx.tick().sample(dut.o.valid, dut.o.payload)
            cycles += 1
            assert cycles < 100 * len(beats) + 1000, "timeout"
            if valid and ready:
                got.append({"win": [int(v) for v in p.win], "full": int(p.full),
                            "sof": int(p.sof), "eol": int(p.eol)})
        ctx.set(dut.o.ready, 1)
        for _ in range(drain):
            _, _, valid = await ctx.tick().sample(dut.o.valid)
            assert not valid, "more output beats than input beats"
        for _ in range(1000):
            if not ctx.get(dut.busy):
                break
            await ctx.tick()
        else:
            raise AssertionError("busy still high")

    async def reader(ctx):
        pending, rv = deque(), False
        while True:
            ar_rdy = go()
            ctx.set(axi.arready, ar_rdy)
            if not rv and pending and go():
                data, last = pending.popleft()
                ctx.set(axi.rdata, data)
                ctx.set(axi.rlast, last)
                rv = True
            ctx.set(axi.rvalid, rv)
            _, _, arvalid, araddr, arlen, rready = await ctx.tick().sample(
                axi.arvalid, axi.araddr, axi.arlen, axi.rready)
            if arvalid and ar_rdy:
                for k in range(arlen + 1):
                    a = araddr + k * nb
                    pending.append((int.from_bytes(mem[a:a + nb], "little"), k == arlen))
            if rv and rready:
                rv = False

    async def writer(ctx):
        aws, ws, bq, bv = deque(), deque(), deque(), False
        cycle = 0
        while True:
            cycle += 1
            aw_rdy, w_rdy = go(), go()
            ctx.set(axi.awready, aw_rdy)
            ctx.set(axi.wready, w_rdy)
            if not bv and bq and bq[0][0] <= cycle and go():
                _, addr, data = bq.popleft()
                mem[addr:addr + len(data)] = data
                bv = True
            ctx.set(axi.bvalid, bv)
            _, _, awvalid, awaddr, awlen, wvalid, wdata, wlast, bready = \
                await ctx.tick().sample(axi.awvalid, axi.awaddr, axi.awlen, axi.wvalid,
                                        axi.wdata, axi.wlast, axi.bready)
            if awvalid and aw_rdy:
                aws.append((awaddr, awlen + 1))
            if wvalid and w_rdy:
                ws.append((wdata, wlast))
            if aws and len(ws) >= aws[0][1]:
                addr, nbeats = aws.popleft()
                burst = [ws.popleft() for _ in range(nbeats)]
                assert [last for _, last in burst] == [0] * (nbeats - 1) + [1]
                bq.append((cycle + write_latency, addr,
                           b"".join(d.to_bytes(nb, "little") for d, _ in burst)))
            if bv and bready:
                bv = False

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(source, background=True)
    sim.add_testbench(reader, background=True)
    sim.add_testbench(writer, background=True)
    sim.add_testbench(sink)
    sim.run()
    return got, mem


@pytest.mark.parametrize("p_stall", [0.0, 0.3])
@pytest.mark.parametrize("h", [2, 1])
def test_ddr_history_amaranth(h, p_stall):
    """Fast tier: small configuration, 8 x 2 frames (two chunks per frame) and 8 x 1
    (one), 32-bit data, 8-pixel bursts; every beat exact and the final memory content.
    The model memory's write latency makes a read that does not wait for the write
    response of its address return stale words."""
    cfg = small_config()
    w, base, dw = 8, 0x20, 32
    dogs = random_dogs(cfg, 2 * cfg.nt, h, w, seed=5)
    dut = DdrHistory(cfg=cfg, width=w, height=h, base=base, data_width=dw, burst_pixels=8)
    got, mem = run_amaranth(dut, cfg, dogs, base=base, data_width=dw, p_stall=p_stall,
                            seed=7)
    win, full = expected(dogs, cfg)
    n, pixels = len(dogs), h * w
    record_count(len(got), dogs.size)
    assert len(got) == dogs.size
    for k, g in enumerate(got):
        want = {"win": win[k].tolist(), "full": int(full[k]), "sof": int(k % pixels == 0),
                "eol": int(k % w == w - 1)}
        assert g == want, (k, g, want)
    record_beats(len(got))
    banks = cfg.nt - 1
    for b in range(banks):
        f = max(f for f in range(n) if f % banks == b)
        stored = np.frombuffer(bytes(mem[base + 2 * b * pixels:base + 2 * (b + 1) * pixels]),
                               dtype="<i2")
        assert np.array_equal(stored, dogs[f].ravel()), b


# --- cocotb + Verilator ----------------------------------------------------------------

# (config, width, height, data_width, burst_pixels, slots, base)
SETS = {
    "small-16x8-d64": ("small", 16, 8, 64, 16, 2, 0),
    "small-16x8-d32-b8-s3": ("small", 16, 8, 32, 8, 3, 0x40),
    "small-16x8-d128-s3-base": ("small", 16, 8, 128, 16, 3, 0x1_0000),
    "small-16x1-d64": ("small", 16, 1, 64, 16, 2, 0),
    "small-16x2-d16": ("small", 16, 2, 16, 8, 2, 0),
    "default-16x4-d64": ("default", 16, 4, 64, 16, 2, 0),
    "default-16x4-d128": ("default", 16, 4, 128, 16, 2, 0x800),
}


def build(key):
    config, width, height, dw, bp, slots, base = SETS[key]
    cfg = CONFIGS[config]
    dut = DdrHistory(cfg=cfg, width=width, height=height, base=base, data_width=dw,
                     burst_pixels=bp, slots=slots)
    return cfg, dut


def run(key, stall, *, frames=None, seed=1, fault="none"):
    config, width, height, dw, bp, slots, base = SETS[key]
    cfg, dut = build(key)
    n = frames or cfg.nt + 3
    dogs = random_dogs(cfg, n, height, width, seed=seed)
    win, full = expected(dogs, cfg)
    ram = base + DdrHistory.memory_bytes(cfg=cfg, width=width, height=height)
    d = {"config": config, "dog": dogs.astype(np.int64), "win": win, "full": full,
         "base": base, "ram_size": 1 << max(12, (ram - 1).bit_length()),
         "stall_in": stall, "stall_out": stall, "axi_pause": stall, "seed": seed,
         "timeout": 60 * dogs.size * cfg.nt + 5000, "fault": fault}
    rdir = runner.run(dut, name=f"ddr-history-{key}", test_module="test_ddr_history",
                      data=d)
    res = json.loads((rdir / "result.json").read_text())
    # sim/test_ddr_history.py compared every beat before saving the result
    record_beats(res["pixels"])
    return res


#: Upper bounds of the steady-state cycles per pixel without stalls (AxiRam model:
#: about one read beat per cycle; see the docstring of DdrHistory).
STEADY_MAX = {
    "small-16x8-d64": 1.6, "small-16x8-d32-b8-s3": 2.2, "small-16x8-d128-s3-base": 1.1,
    "small-16x1-d64": 3.3, "small-16x2-d16": 4.3, "default-16x4-d64": 3.7,
    "default-16x4-d128": 2.0,
}


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("key", ["small-16x8-d64", "default-16x4-d64"])
def test_ddr_history(key, stall):
    res = run(key, stall)
    if stall == "none":
        print(f"ddr history {key}: {res['steady']:.3f} cycles/pixel steady, "
              f"{res['cycles'] / res['pixels']:.3f} overall, first output after "
              f"{res['first_out']} cycles")
        assert res["steady"] <= STEADY_MAX[key]


@pytest.mark.parametrize("stall", ["none", "random"])
@pytest.mark.parametrize("key", ["small-16x8-d32-b8-s3", "small-16x8-d128-s3-base",
                                 "small-16x1-d64", "small-16x2-d16", "default-16x4-d128"])
def test_ddr_history_params(key, stall):
    nt = CONFIGS[SETS[key][0]].nt
    res = run(key, stall, frames=2 * nt + 1 if nt < 8 else nt + 3, seed=2)
    if stall == "none":
        print(f"ddr history {key}: {res['steady']:.3f} cycles/pixel steady")
        assert res["steady"] <= STEADY_MAX[key]


@pytest.mark.parametrize("fault", ["read", "write"])
def test_ddr_history_error(fault):
    run("small-16x8-d64", "random", fault=fault, seed=3)


@pytest.mark.parametrize("key", list(SETS))
def test_ddr_history_lint(key):
    runner.lint(build(key)[1], name=f"ddr-history-{key}")


def test_ddr_history_ports():
    cfg, dut = build("small-16x8-d64")
    sig = dut.signature.members["m_axi"].signature
    assert sig == Axi4Signature(addr_width=32, data_width=64, id_width=1)
    assert sig != Axi4Signature(addr_width=32, data_width=128, id_width=1)
    assert repr(sig) == "Axi4Signature(addr_width=32, data_width=64, id_width=1)"
    assert dut.signature.members["m_axi"].flow == wiring.Out
    text = runner.verilog(dut)
    for port in ("m_axi__awaddr", "m_axi__wdata", "m_axi__bresp", "m_axi__rlast",
                 "m_axi__arqos", "i__payload", "o__payload", "error", "busy"):
        assert port in text
    assert DdrHistory.bytes_per_pixel(DEFAULT) == (28, 2)
    assert DdrHistory.memory_bytes(cfg=DEFAULT, width=320, height=240) == 14 * 2 * 76800
    assert dut.buffer_bits() == 5 * 2 * 16 * 12


@pytest.mark.parametrize("kwargs,match", [
    ({"width": 10, "height": 3}, "burst_pixels must divide"),
    ({"burst_pixels": 12}, "power of two"),
    ({"data_width": 8}, "data_width"),
    ({"data_width": 512}, "data_width"),
    ({"base": 8}, "multiple of the 32-byte burst"),
    ({"slots": 0}, "slots"),
    ({"addr_width": 9}, "address space"),
])
def test_ddr_history_bad_params(kwargs, match):
    args = {"cfg": small_config(), "width": 16, "height": 8, **kwargs}
    with pytest.raises(ValueError, match=match):
        DdrHistory(**args)


def test_axi4_signature_args():
    with pytest.raises(ValueError):
        Axi4Signature(addr_width=32, data_width=48)
    with pytest.raises(TypeError):
        Axi4Signature(addr_width=0, data_width=32)
    with pytest.raises(TypeError):
        Axi4Signature(addr_width=32, data_width=32, id_width=0)
    sig = Axi4Signature(addr_width=40, data_width=256, id_width=4)
    assert Shape.cast(sig.members["wstrb"].shape).width == 32
    assert sig.members["rid"].flow == wiring.In and sig.members["arid"].flow == wiring.Out
    assert hash(sig) == hash(Axi4Signature(addr_width=40, data_width=256, id_width=4))
