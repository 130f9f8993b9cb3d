"""cocotb module: the external-memory frame history
(:class:`tauflow.rtl.ddr_history.DdrHistory`) on a cocotbext-axi ``AxiRam``
(``tests/test_rtl_ddr_history.py``).

Test data (:func:`tauflow.sim.runner.load_data`): ``config`` (``"default"`` or ``"small"``);
``dog`` ``(frames, H, W)`` input codes; ``win`` ``(frames * H * W, nt)`` and ``full``
``(frames * H * W,)`` the expected output of every beat; ``base``, ``ram_size`` (bytes);
``stall_in``, ``stall_out``, ``seed`` (:meth:`~tauflow.sim.streams.Stall.named`);
``axi_pause`` (``"none"``, ``"periodic"`` or ``"random"``: pause generators on all five
channels of the RAM); ``timeout`` (cycles); ``fault`` (``"none"``, ``"read"``,
``"write"``: make the RAM answer one beat with SLVERR, :mod:`tauflow.sim.faults`).  The
RAM starts filled with seeded random bytes.

Checks: every output beat (window, ``full``, ``sof`` / ``eol``) exactly, nothing left
over, every input taken; then, once ``busy`` is low, each bank's memory content (the
last frame written to it, 16-bit little-endian sign-extended words) and the cycles
``error`` was high (none, or one after a fault).  Result
(:func:`~tauflow.sim.runner.save_result`): ``cycles`` (first input to last output
transfer), ``pixels``, ``steady`` (cycles per output beat over the middle half of the
stream), ``first_out``.  Throughout, the master's AXI
channels are checked to hold ``valid`` and the payload until ``ready``.
"""

from __future__ import annotations

import random

import cocotb
import numpy as np
from cocotb.clock import Clock
from cocotb.triggers import ClockCycles, FallingEdge, RisingEdge
from cocotb.utils import get_sim_time
from cocotbext.axi import AxiBus, AxiRam

from tauflow.model.config import DEFAULT, small_config
from tauflow.rtl.layouts import dog_layout, history_layout
from tauflow.sim.faults import Fault, FaultyMemory
from tauflow.sim.runner import load_data, save_result
from tauflow.sim.streams import PERIOD_NS, Stall, StreamSink, StreamSource

CONFIGS = {"default": lambda: DEFAULT, "small": small_config}


def pause_generator(kind: str, seed: int, phase: int):
    """AXI channel pauses (``True``: the channel is paused this cycle)."""
    if kind == "periodic":
        def gen():
            while True:
                yield from [False] * (4 + phase)
                yield from [True] * (1 + phase % 3)
        return gen()
    if kind == "random":
        def gen():
            rng = random.Random(seed * 16 + phase)
            while True:
                yield rng.random() < 0.3
        return gen()
    raise ValueError(f"unknown pause pattern {kind!r}")


#: The master's channels and the members that must hold while ``valid`` waits for
#: ``ready``.
HELD = {
    "ar": ["arid", "araddr", "arlen", "arsize", "arburst", "arlock", "arcache", "arprot",
           "arqos"],
    "aw": ["awid", "awaddr", "awlen", "awsize", "awburst", "awlock", "awcache", "awprot",
           "awqos"],
    "w": ["wdata", "wstrb", "wlast"],
}


class TB:
    def __init__(self, dut, d):
        self.dut = dut
        self.d = d
        self.cfg = CONFIGS[d["config"]]()
        self.period_ns = PERIOD_NS
        self.violations: list[str] = []
        self.waits = 0      # cycles a master's valid waited for ready (the check's reach)
        self.errors = 0     # cycles error was high

    async def start(self):
        """Clock, reset held while the RAM model and the stream ports come up (so the
        AXI inputs are driven before the first cycle out of reset)."""
        dut, d = self.dut, self.d
        Clock(dut.clk, self.period_ns, unit="ns").start()
        dut.rst.value = 1
        bus = AxiBus.from_prefix(dut, "m_axi", bus_separator="__")
        self.ram = AxiRam(bus, dut.clk, dut.rst, size=int(d["ram_size"]))
        # Undefined memory content: the words of frames before reset must not show.
        rng = random.Random(int(d["seed"]) + 99)
        self.initial = rng.randbytes(int(d["ram_size"]))
        self.ram.write(0, self.initial)
        if d["axi_pause"] != "none":
            chans = [self.ram.write_if.aw_channel, self.ram.write_if.w_channel,
                     self.ram.write_if.b_channel, self.ram.read_if.ar_channel,
                     self.ram.read_if.r_channel]
            for k, ch in enumerate(chans):
                ch.set_pause_generator(pause_generator(d["axi_pause"], int(d["seed"]), k))
        self.src = StreamSource(dut, "i", dog_layout(self.cfg),
                                stall=Stall.named(d["stall_in"], int(d["seed"])))
        self.sink = StreamSink(dut, "o", history_layout(self.cfg),
                               stall=Stall.named(d["stall_out"], int(d["seed"]), phase=1))
        await ClockCycles(dut.clk, 3)
        await RisingEdge(dut.clk)
        dut.rst.value = 0
        cocotb.start_soon(self.check_axi())

    async def check_axi(self):
        """AXI handshake rule on the master's channels, sampled at the falling edge:
        once ``valid`` is high it stays high, with its payload unchanged, until
        ``ready``."""
        dut = self.dut
        sig = {ch: (getattr(dut, f"m_axi__{ch}valid"), getattr(dut, f"m_axi__{ch}ready"),
                    [getattr(dut, f"m_axi__{f}") for f in fields])
               for ch, fields in HELD.items()}
        waiting = {}
        while True:
            await FallingEdge(dut.clk)
            for ch, (valid, ready, fields) in sig.items():
                v = int(valid.value)
                payload = [int(f.value) for f in fields]
                if ch in waiting and (not v or payload != waiting[ch]):
                    self.violations.append(
                        f"{ch} at {get_sim_time('ns')} ns: valid {v}, payload {payload} "
                        f"after {waiting[ch]} waited for ready")
                waiting.pop(ch, None)
                if v and not int(ready.value):
                    waiting[ch] = payload
                    self.waits += 1
            self.errors += int(dut.error.value)

    def inject(self, kind: str, address: int) -> list:
        """The RAM answers the first read or write of the beat holding ``address`` with
        SLVERR, once (a read returns zeros, a write is dropped).  Returns the list of
        beats hit (:attr:`~tauflow.sim.faults.FaultyMemory.hits`)."""
        return FaultyMemory(self.ram, [Fault(kind, lo=address, hi=address + 1,
                                             limit=1)]).hits


@cocotb.test()
async def ddr_history_stream(dut):
    d = load_data()
    tb = TB(dut, d)
    cfg = tb.cfg
    nt = cfg.nt
    dogs = np.asarray(d["dog"])
    n, h, w = dogs.shape
    pixels = h * w
    want_win, want_full = np.asarray(d["win"]), np.asarray(d["full"])
    base = int(d["base"])
    await tb.start()

    hit = []
    if d["fault"] != "none":
        # A word of bank 1, first read in frame 0 (masked: the window is unaffected),
        # first written in frame 1 (dropped: frames 2 .. nt read the old word).
        hit = tb.inject(d["fault"], base + 2 * pixels + 2 * (pixels // 2))

    tb.src.send({"dog": int(dogs[f, y, x]), "sof": int(y == 0 and x == 0),
                 "eol": int(x == w - 1)}
                for f in range(n) for y in range(h) for x in range(w))
    await tb.sink.wait(dogs.size, timeout_cycles=int(d["timeout"]))
    await tb.sink.assert_empty(cycles=200)
    assert tb.src.idle, "input beats left over"

    banks = nt - 1
    last = {k: max(f for f in range(n) if f % banks == k) for k in range(min(banks, n))}
    mem_want = {k: dogs[f].ravel().astype(np.int64) for k, f in last.items()}
    if d["fault"] == "write" and hit:
        # The dropped beat keeps the memory's initial words, which frames 2 .. nt read
        # back (the low cfg.fx.dog bits, signed) in place of frame 1's.
        addr, length = hit[0]["addr"], hit[0]["length"]
        first = (addr - base - 2 * pixels) // 2
        lost = np.arange(first, first + length // 2)
        old = np.frombuffer(tb.initial[addr:addr + length], dtype="<i2").astype(np.int64)
        bits = cfg.fx.dog.width
        old_codes = ((old & ((1 << bits) - 1)) ^ (1 << (bits - 1))) - (1 << (bits - 1))
        want_win = want_win.copy()
        for f in range(2, min(n, banks + 2)):
            want_win[f * pixels + lost, banks + 1 - f] = old_codes
        if n <= 1 + banks:      # frame 1 is the last written to bank 1
            mem_want[1][lost] = old

    bad = []
    for k, g in enumerate(tb.sink.beats):
        f, rem = divmod(k, pixels)
        y, x = divmod(rem, w)
        want = {"win": want_win[k].tolist(), "full": int(want_full[k]),
                "sof": int(y == 0 and x == 0), "eol": int(x == w - 1)}
        if g != want:
            bad.append(f"beat {k} (frame {f}, y={y}, x={x}): got {g}, want {want}")
    assert not bad, f"{len(bad)} of {dogs.size} beats differ; first {bad[:3]}"

    for _ in range(10_000):
        if not int(dut.busy.value):
            break
        await RisingEdge(dut.clk)
    else:
        raise AssertionError("busy still high 10 000 cycles after the last beat")
    await ClockCycles(dut.clk, 2)
    assert not int(dut.busy.value)

    for k, want in mem_want.items():
        raw = tb.ram.read(base + k * 2 * pixels, 2 * pixels)
        got = np.frombuffer(raw, dtype="<i2").astype(np.int64)
        assert np.array_equal(got, want), (
            f"bank {k}: memory differs from the last frame written to it at pixels "
            f"{np.flatnonzero(got != want)[:4].tolist()}")

    assert not tb.violations, (f"{len(tb.violations)} AXI handshake violations, first "
                               f"{tb.violations[:3]}")
    if d["axi_pause"] != "none":
        assert tb.waits, "the RAM's pauses never made the master wait"
    if d["fault"] == "none":
        assert tb.errors == 0, "error set without a fault"
    else:
        assert hit, f"the injected {d['fault']} fault was never hit"
        assert tb.errors == 1, f"error high {tb.errors} cycles after one {d['fault']} fault"

    cin, cout = np.array(tb.src.cycles), np.array(tb.sink.cycles)
    q1, q3 = len(cout) // 4, 3 * len(cout) // 4
    steady = (cout[q3] - cout[q1]) / (q3 - q1)
    cycles = int(cout[-1] - cin[0] + 1)
    save_result({"cycles": cycles, "pixels": int(dogs.size), "steady": float(steady),
                 "first_out": int(cout[0] - cin[0]), "axi_waits": tb.waits})
    dut._log.info("%d pixels, %d cycles (%.3f per pixel), steady state %.3f cycles/pixel",
                  dogs.size, cycles, cycles / dogs.size, steady)
