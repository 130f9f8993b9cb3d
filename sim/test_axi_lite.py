"""cocotb tests of :class:`tauflow.rtl.axi_lite.Registers` through cocotbext-axi's
``AxiLiteMaster`` (driven by ``tests/test_rtl_axi_lite.py``).

Test data (:func:`tauflow.sim.runner.load_data`): ``regs`` (the table, one dict per
:class:`~tauflow.rtl.axi_lite.Reg`), ``unmapped`` (byte addresses that map nothing),
``pause`` (``"none"`` or ``"random"``: seeded pause generators on all five channels,
the master's sources idle and its sinks not ready), ``seed``, ``n_random`` (operations
of the random traffic test).

The master's ``read`` / ``write`` return the response (``AxiLiteReadResp`` /
``AxiLiteWriteResp`` with ``resp``) and raise nothing on SLVERR, so every call here
checks ``resp``; ``read_dword`` and friends drop it and are not used.  Concurrent
operations run as tasks (``cocotb.start_soon(master.write(...))``, awaited for the
response) rather than ``init_write`` / ``init_read``, whose ``Event.data`` cocotb 2
deprecates.  Warnings raised from this package's code are errors here.
"""

from __future__ import annotations

import random
import warnings

import cocotb
from cocotb.triggers import ClockCycles, FallingEdge
from cocotbext.axi import AxiLiteBus, AxiLiteMaster, AxiResp

from tauflow.rtl.axi_lite import Reg
from tauflow.sim.runner import load_data
from tauflow.sim.stalls import pattern
from tauflow.sim.streams import clock_reset

WORD = 4

warnings.filterwarnings("error", module=r"tauflow\.")


def _pauses(seed: int, p: float = 0.4):
    """cocotbext-axi pause generator (``True``: pause): :mod:`tauflow.sim.stalls`'
    ``random`` pattern, a fraction ``p`` of the cycles paused."""
    return (not go for go in pattern("random", p=p).decisions(seed))


class TB:
    """Clock, reset, the master, input drivers and a pulse counter per ``wo`` register."""

    def __init__(self, dut, d):
        self.dut = dut
        self.d = d
        self.regs = {r["name"]: Reg(**r) for r in d["regs"]}
        self.rng = random.Random(d["seed"])
        for r in self.regs.values():
            if r.access == "ro":
                getattr(dut, r.name).value = 0
            if r.access == "w1c":
                getattr(dut, f"{r.name}_set").value = 0
        #: per ``wo`` register, the data port's value at each ``_we`` pulse
        self.pulses = {r.name: [] for r in self.regs.values() if r.access == "wo"}

    async def start(self):
        await clock_reset(self.dut)
        bus = AxiLiteBus.from_prefix(self.dut, "bus", bus_separator="__")
        self.axil = AxiLiteMaster(bus, self.dut.clk, self.dut.rst)
        if self.d["pause"] == "random":
            w, r = self.axil.write_if, self.axil.read_if
            for k, ch in enumerate([w.aw_channel, w.w_channel, w.b_channel, r.ar_channel,
                                    r.r_channel]):
                ch.set_pause_generator(_pauses(self.d["seed"] * 10 + k))
        for name in self.pulses:
            cocotb.start_soon(self._count(name))
        await ClockCycles(self.dut.clk, 2)

    async def _count(self, name):
        we, data = getattr(self.dut, f"{name}_we"), getattr(self.dut, name)
        while True:
            await FallingEdge(self.dut.clk)
            if we.value:
                self.pulses[name].append(int(data.value))

    async def read(self, addr: int, want_resp=AxiResp.OKAY) -> int:
        r = await self.axil.read(addr, WORD)
        assert r.resp == want_resp, f"read {addr:#x}: {r.resp!r}, not {want_resp!r}"
        return int.from_bytes(r.data, "little")

    async def write(self, addr: int, value: int, want_resp=AxiResp.OKAY, *,
                    lanes: range = range(WORD)) -> None:
        """Write the bytes ``lanes`` of ``value`` (wstrb set for those lanes only)."""
        data = value.to_bytes(WORD, "little")[lanes.start:lanes.stop]
        r = await self.axil.write(addr + lanes.start, data)
        assert r.resp == want_resp, f"write {addr:#x}: {r.resp!r}, not {want_resp!r}"

    async def set_bits(self, name: str, bits: int) -> None:
        """Drive ``<name>_set`` for one cycle."""
        port = getattr(self.dut, f"{name}_set")
        await FallingEdge(self.dut.clk)
        port.value = bits
        await FallingEdge(self.dut.clk)
        port.value = 0

    async def drive(self, name: str, value: int) -> None:
        await FallingEdge(self.dut.clk)
        getattr(self.dut, name).value = value

    async def finish(self):
        await self.axil.wait()
        await ClockCycles(self.dut.clk, 10)
        assert self.axil.idle()


def _mask(r: Reg) -> int:
    return (1 << r.width) - 1


def _by(tb, access):
    return [r for r in tb.regs.values() if r.access == access]


@cocotb.test(timeout_time=1, timeout_unit="ms")
async def ro_rw(dut):
    """ro values driven by the test read back; rw reset values, full and partial
    writes read back."""
    tb = TB(dut, load_data())
    await tb.start()
    for r in _by(tb, "rw"):
        assert await tb.read(r.offset) == r.init, r.name
    for _ in range(8):
        for r in _by(tb, "ro"):
            v = tb.rng.getrandbits(r.width)
            await tb.drive(r.name, v)
            assert await tb.read(r.offset) == v, r.name
            await tb.write(r.offset, ~v & _mask(r))
            assert await tb.read(r.offset) == v, f"{r.name} changed by a write"
    for r in _by(tb, "rw"):
        model = r.init
        for _ in range(16):
            v = tb.rng.getrandbits(32)
            lo = tb.rng.randrange(WORD)
            lanes = range(lo, tb.rng.randrange(lo, WORD) + 1)
            await tb.write(r.offset, v, lanes=lanes)
            m = sum(0xFF << 8 * j for j in lanes)
            model = (model & ~m | v & m) & _mask(r)
            assert await tb.read(r.offset) == model, r.name
            assert int(getattr(dut, r.name).value) == model
    await tb.finish()


@cocotb.test(timeout_time=1, timeout_unit="ms")
async def wo_pulses(dut):
    """One ``_we`` pulse per write, with the written value on the data port; reads 0."""
    tb = TB(dut, load_data())
    await tb.start()
    want = {}
    for r in _by(tb, "wo"):
        want[r.name] = []
        for _ in range(20):
            v = tb.rng.getrandbits(r.width)
            await tb.write(r.offset, v)
            want[r.name].append(v)
        assert await tb.read(r.offset) == 0
    await tb.finish()
    assert tb.pulses == want


@cocotb.test(timeout_time=1, timeout_unit="ms")
async def w1c(dut):
    """Bits set by the port stay until written with 1; writes of 0 clear nothing."""
    tb = TB(dut, load_data())
    await tb.start()
    for r in _by(tb, "w1c"):
        model = 0
        assert await tb.read(r.offset) == 0
        for _ in range(16):
            bits = tb.rng.getrandbits(r.width)
            await tb.set_bits(r.name, bits)
            model |= bits
            assert await tb.read(r.offset) == model
            assert int(getattr(dut, r.name).value) == model
            clr = tb.rng.getrandbits(r.width)
            await tb.write(r.offset, clr)
            model &= ~clr
            assert await tb.read(r.offset) == model
    await tb.finish()


@cocotb.test(timeout_time=1, timeout_unit="ms")
async def unmapped(dut):
    """SLVERR with data 0 and no side effect; the registers around are untouched."""
    tb = TB(dut, load_data())
    await tb.start()
    before = {r.name: await tb.read(r.offset) for r in tb.regs.values()}
    for a in tb.d["unmapped"]:
        assert await tb.read(a, AxiResp.SLVERR) == 0
        await tb.write(a, 0xFFFFFFFF, AxiResp.SLVERR)
        await tb.write(a, 0x12345678, AxiResp.SLVERR, lanes=range(1, 3))
    after = {r.name: await tb.read(r.offset) for r in tb.regs.values()}
    await tb.finish()
    assert after == before
    assert all(p == [] for p in tb.pulses.values())


@cocotb.test(timeout_time=1, timeout_unit="ms")
async def random_traffic(dut):
    """Seeded random reads and writes of every register and unmapped addresses against a
    model, one at a time; then a burst of concurrent reads and writes."""
    d = load_data()
    tb = TB(dut, d)
    await tb.start()
    regs = list(tb.regs.values())
    model = {r.name: r.init for r in regs}
    inputs = {r.name: 0 for r in regs if r.access == "ro"}
    want_pulses = {name: [] for name in tb.pulses}
    for _ in range(d["n_random"]):
        op = tb.rng.choice(["read", "write", "write", "bad", "drive", "set"])
        r = tb.rng.choice(regs)
        if op == "read":
            want = {"ro": inputs.get(r.name), "rw": model[r.name], "wo": 0,
                    "w1c": model[r.name]}[r.access]
            assert await tb.read(r.offset) == want, r.name
        elif op == "write":
            v = tb.rng.getrandbits(32)
            lo = tb.rng.randrange(WORD)
            lanes = range(lo, tb.rng.randrange(lo, WORD) + 1)
            await tb.write(r.offset, v, lanes=lanes)
            m = sum(0xFF << 8 * j for j in lanes) & _mask(r)
            if r.access in ("rw", "wo"):
                model[r.name] = model[r.name] & ~m | v & m
            if r.access == "wo":
                want_pulses[r.name].append(model[r.name])
            if r.access == "w1c":
                model[r.name] &= ~(v & m)
        elif op == "bad":
            a = tb.rng.choice(d["unmapped"])
            if tb.rng.random() < 0.5:
                assert await tb.read(a, AxiResp.SLVERR) == 0
            else:
                await tb.write(a, tb.rng.getrandbits(32), AxiResp.SLVERR)
        elif op == "drive" and r.access == "ro":
            inputs[r.name] = tb.rng.getrandbits(r.width)
            await tb.drive(r.name, inputs[r.name])
        elif op == "set" and r.access == "w1c":
            bits = tb.rng.getrandbits(r.width)
            await tb.set_bits(r.name, bits)
            model[r.name] |= bits
    await tb.axil.wait()
    await ClockCycles(dut.clk, 5)
    assert tb.pulses == want_pulses

    # Concurrent: writes queue in order behind each other, reads run alongside.
    rw = _by(tb, "rw")[-1]
    ro = _by(tb, "ro")[0]
    wo = _by(tb, "wo")[0]
    ops = []
    vals = [tb.rng.getrandbits(rw.width) for _ in range(12)]
    cmds = [tb.rng.getrandbits(wo.width) for _ in range(12)]
    for v, c in zip(vals, cmds):
        ops.append(("w", tb.axil.write(rw.offset, v.to_bytes(WORD, "little"))))
        ops.append(("w", tb.axil.write(wo.offset, c.to_bytes(WORD, "little"))))
        ops.append(("r", tb.axil.read(ro.offset, WORD)))
        ops.append(("e", tb.axil.read(d["unmapped"][0], WORD)))
    tasks = [(kind, cocotb.start_soon(op)) for kind, op in ops]
    for kind, task in tasks:
        res = await task
        assert res.resp == (AxiResp.SLVERR if kind == "e" else AxiResp.OKAY), (kind, res)
        if kind == "r":
            assert int.from_bytes(res.data, "little") == inputs[ro.name]
        if kind == "e":
            assert res.data == bytes(WORD)
    await tb.finish()
    assert await tb.read(rw.offset) == vals[-1]
    assert tb.pulses[wo.name][len(want_pulses[wo.name]):] == cmds


@cocotb.test(timeout_time=1, timeout_unit="ms")
async def back_to_back(dut):
    """Reads and writes issued without waiting: every response in order, the pulse
    count exact (no transfer lost or repeated)."""
    tb = TB(dut, load_data())
    await tb.start()
    wo = _by(tb, "wo")[0]
    rw = _by(tb, "rw")[-1]
    n = 50
    writes = [cocotb.start_soon(tb.axil.write(wo.offset, k.to_bytes(WORD, "little")))
              for k in range(n)]
    reads = [cocotb.start_soon(tb.axil.read(rw.offset, WORD)) for _ in range(n)]
    results = [await t for t in writes + reads]
    assert all(r.resp == AxiResp.OKAY for r in results)
    await tb.finish()
    assert tb.pulses[wo.name] == list(range(n))
    assert all(int.from_bytes(r.data, "little") == rw.init for r in results[n:])
