"""cocotb tests of :class:`tauflow.rtl.forest.Forest` (driven by ``tests/test_rtl_forest.py``).

Test data (:func:`tauflow.sim.runner.load_data`): ``config`` (``Config.describe()``),
``feat_x``, ``feat_y`` ``(n, n_inputs)`` feature codes, ``ok_x``, ``ok_y`` ``(n,)``; the
expected ``vx``, ``vy`` and the stage's exact ``interval`` and ``latency`` per sample
(``forest_cycles`` of ``tests/helpers.py``); ``stall_in``, ``stall_out``, ``seed``,
``stall_scale`` (:meth:`~tauflow.sim.streams.Stall.named`).
``forest_rewrite`` also takes ``wr_tree``, ``wr_words`` (the new tree's node words) and
``vx2``, ``vy2``, ``interval2``, ``latency2`` (expected with the new tree).
``forest_banks`` (a ``banks=2`` build, ``tests/test_rtl_forest_banks.py``) also takes
``bank`` ``(n,)`` (each pixel's, driven with its beat), ``phases`` (list of ``bank``,
``after``, ``wait_free``, ``deadline``: once ``after`` pixels have been taken, and with
``wait_free`` once ``bank_busy`` shows the bank free, write the rows ``(tree, addr,
word)`` of ``wr_<phase>`` into ``bank``, ``wr_en`` every ``write_gaps`` cycles at random;
the phase must end 3 cycles before pixel ``deadline`` is taken), ``overrun`` (its
expected value at the end) and ``vx``, ``vy``, ``interval``, ``latency`` per pixel.

Result (:func:`tauflow.sim.runner.save_result`): ``cycles_per_pixel``, the mean cycles
between input transfers of the first stream (the measured steady state, lane fill
excluded: it counts from the first transfer), and the list ``streams`` of every stream's.
"""

from __future__ import annotations

import random

import cocotb
import numpy as np
from cocotb.triggers import ClockCycles, FallingEdge, RisingEdge

from tauflow.model.config import Config
from tauflow.rtl.layouts import flow_layout, forest_in_layout
from tauflow.sim.runner import load_data, save_result
from tauflow.sim.streams import Stall, StreamSink, StreamSource, clock_reset


class TB:
    def __init__(self, dut, d):
        self.dut = dut
        self.d = d
        self.cfg = Config.from_dict(d["config"])
        scale = d["stall_scale"]
        self.src = StreamSource(dut, "i", forest_in_layout(self.cfg),
                                stall=Stall.named(d["stall_in"], d["seed"], scale=scale))
        self.sink = StreamSink(dut, "o", flow_layout(self.cfg),
                               stall=Stall.named(d["stall_out"], d["seed"], phase=1,
                                                 scale=scale))
        dut.wr_en.value = 0
        dut.wr_tree.value = 0
        dut.wr_addr.value = 0
        dut.wr_data.value = 0
        dut.wr_bank.value = 0
        dut.bank.value = 0
        self.cycles_per_pixel = []

    def beats(self):
        d = self.d
        n = len(d["ok_x"])
        return [{"feat_x": d["feat_x"][k].tolist(), "feat_y": d["feat_y"][k].tolist(),
                 "ok_x": int(d["ok_x"][k]), "ok_y": int(d["ok_y"][k]),
                 "sof": int(k == 0), "eol": int(k == n - 1)} for k in range(n)]

    async def stream(self, vx, vy, interval, latency):
        """Send every sample, check every output and the exact cycle counts."""
        first_in, first_out = len(self.src.cycles), len(self.sink.beats)
        beats = self.beats()
        self.src.send(beats)
        n = len(beats)
        await self.sink.wait(first_out + n, timeout_cycles=200 * n + 1000)
        await self.sink.assert_empty()
        assert self.src.idle
        got = self.sink.beats[first_out:]
        bad = []
        for k, (g, b) in enumerate(zip(got, beats)):
            want = {"vx": int(vx[k]), "vy": int(vy[k]), "ok_x": b["ok_x"],
                    "ok_y": b["ok_y"], "sof": b["sof"], "eol": b["eol"]}
            if g != want:
                bad.append((k, g, want))
        assert not bad, f"{len(bad)} of {n} outputs differ, first {bad[:3]}"
        cin = np.array(self.src.cycles[first_in:])
        cout = np.array(self.sink.cycles[first_out:])
        if self.d["stall_out"] == "none":
            lat = cout - cin
            assert np.array_equal(lat, latency), (
                f"latency differs at {np.flatnonzero(lat != latency)[:5]}: "
                f"{lat[lat != latency][:5]} != {latency[lat != latency][:5]}")
        if self.d["stall_in"] == "none" and self.d["stall_out"] == "none":
            gap = np.diff(cin)
            assert np.array_equal(gap, interval[:-1]), (
                f"interval differs at {np.flatnonzero(gap != interval[:-1])[:5]}")
        cpp = float(cin[-1] - cin[0]) / (n - 1)
        self.dut._log.info("%d samples, %d cycles, %.2f cycles per sample between input "
                           "transfers", n, int(cout[-1] - cin[0]), cpp)
        self.cycles_per_pixel.append(cpp)

    def save(self) -> None:
        save_result({"cycles_per_pixel": self.cycles_per_pixel[0],
                     "streams": self.cycles_per_pixel})

    async def write_tree(self, tree: int, words) -> None:
        dut = self.dut
        for a, w in enumerate(words):
            await RisingEdge(dut.clk)
            dut.wr_tree.value = tree
            dut.wr_addr.value = a
            dut.wr_data.value = int(w)
            dut.wr_en.value = 1
        await RisingEdge(dut.clk)
        dut.wr_en.value = 0


@cocotb.test()
async def forest_stream(dut):
    d = load_data()
    await clock_reset(dut)
    tb = TB(dut, d)
    await tb.stream(d["vx"], d["vy"], d["interval"], d["latency"])
    tb.save()


@cocotb.test()
async def forest_rewrite(dut):
    d = load_data()
    await clock_reset(dut)
    tb = TB(dut, d)
    await tb.stream(d["vx"], d["vy"], d["interval"], d["latency"])
    await tb.write_tree(int(d["wr_tree"]), d["wr_words"])
    await tb.stream(d["vx2"], d["vy2"], d["interval2"], d["latency2"])
    tb.save()


async def drive_bank(tb, bank):
    """``bank`` of the beat on offer: beat ``len(src.cycles)`` (set at the falling edge,
    after the source has counted the transfers of the rising one)."""
    dut, src = tb.dut, tb.src
    while True:
        await FallingEdge(dut.clk)
        k = len(src.cycles)
        if k < len(bank):
            dut.bank.value = int(bank[k])


async def write_phases(tb, d, done):
    dut, src = tb.dut, tb.src
    rng = random.Random(d["seed"])
    lo, hi = d["write_gaps"]
    for p, ph in enumerate(d["phases"]):
        while len(src.cycles) < ph["after"]:
            await RisingEdge(dut.clk)
        if ph["wait_free"]:
            while True:
                await FallingEdge(dut.clk)
                if not (int(dut.bank_busy.value) >> ph["bank"]) & 1:
                    break
        for tree, addr, word in d[f"wr_{p}"]:
            await RisingEdge(dut.clk)
            dut.wr_bank.value = ph["bank"]
            dut.wr_tree.value = int(tree)
            dut.wr_addr.value = int(addr)
            dut.wr_data.value = int(word)
            dut.wr_en.value = 1
            await FallingEdge(dut.clk)
            cyc = src.cycle()               # the rising edge ending the wr_en cycle
            await RisingEdge(dut.clk)
            dut.wr_en.value = 0
            await ClockCycles(dut.clk, rng.randint(lo, hi) - 2)
        done.append(cyc)


@cocotb.test()
async def forest_banks(dut):
    d = load_data()
    await clock_reset(dut)
    tb = TB(dut, d)
    done = []
    cocotb.start_soon(drive_bank(tb, d["bank"]))
    writer = cocotb.start_soon(write_phases(tb, d, done))
    assert int(dut.overrun.value) == 0
    await tb.stream(d["vx"], d["vy"], d["interval"], d["latency"])
    await writer
    for ph, end in zip(d["phases"], done):
        assert tb.src.cycles[ph["deadline"]] >= end + 3, "a write phase ended too late"
    await ClockCycles(dut.clk, 4)
    assert int(dut.overrun.value) == d["overrun"]
    assert int(dut.bank_busy.value) == 0
    tb.save()
