"""AXI4-Lite register block (rtl/axi_lite.py): amaranth.sim unit tests of the handshake
orders, strobes, w1c races and errors; cocotb + Verilator with cocotbext-axi's master;
lint."""

from __future__ import annotations

import dataclasses

import pytest
from amaranth.hdl import Shape
from amaranth.sim import Simulator

from tauflow.rtl.axi_lite import OKAY, SLVERR, AxiLiteSignature, Reg, Registers, register_map
from tauflow.sim import runner

#: One register of each kind, a narrow rw with a reset value, a gap at 0x0c.
REGS = (
    Reg("ident", 0x00, "ro", 32, doc="Core identification"),
    Reg("ctrl", 0x04, "rw", 12, init=0x5A5, doc="Control bits"),
    Reg("scale", 0x08, "rw", 32, doc="Full-width rw, for the strobes"),
    Reg("cmd", 0x10, "wo", 16, doc="Command strobe"),
    Reg("irq", 0x14, "w1c", 8, doc="Interrupt status, write 1 to clear"),
    Reg("level", 0x18, "ro", 5, doc="Narrow read-only input"),
)
UNMAPPED = (0x0C, 0x1C, 0x40, 0xFC)


def addr_of(name: str) -> int:
    return next(r.offset for r in REGS if r.name == name)


# --- amaranth.sim ----------------------------------------------------------------------


class Master:
    """A minimal AXI4-Lite master for async testbenches; each call returns after its
    handshakes, with the cycle count (:attr:`cycle`, one per tick) kept."""

    def __init__(self, ctx, dut):
        self.ctx, self.dut, self.bus = ctx, dut, dut.bus
        self.cycle = 0

    async def tick(self, *sample):
        res = await self.ctx.tick().sample(*sample)
        self.cycle += 1
        return res[2:]

    async def idle(self, n: int, *, check_no_b: bool = False):
        for _ in range(n):
            if check_no_b:
                assert not self.ctx.get(self.bus.bvalid), "B before both AW and W"
            await self.tick()

    async def _hs(self, pairs):
        """Raise each ``(valid, ready)``; drop each once taken; return the cycle of the
        last handshake."""
        ctx = self.ctx
        pending = list(pairs)
        for v, _ in pending:
            ctx.set(v, 1)
        while pending:
            rs = await self.tick(*(r for _, r in pending))
            for (v, _), r in zip(pending, rs):
                if r:
                    ctx.set(v, 0)
            pending = [p for p, r in zip(pending, rs) if not r]
        return self.cycle - 1

    async def aw(self, addr):
        self.ctx.set(self.bus.awaddr, addr)
        return await self._hs([(self.bus.awvalid, self.bus.awready)])

    async def w(self, data, strb=0xF):
        self.ctx.set(self.bus.wdata, data)
        self.ctx.set(self.bus.wstrb, strb)
        return await self._hs([(self.bus.wvalid, self.bus.wready)])

    async def aw_w(self, addr, data, strb=0xF):
        b = self.bus
        self.ctx.set(b.awaddr, addr)
        self.ctx.set(b.wdata, data)
        self.ctx.set(b.wstrb, strb)
        return await self._hs([(b.awvalid, b.awready), (b.wvalid, b.wready)])

    async def b(self):
        b = self.bus
        self.ctx.set(b.bready, 1)
        while True:
            valid, resp = await self.tick(b.bvalid, b.bresp)
            if valid:
                break
        self.ctx.set(b.bready, 0)
        return resp

    async def write(self, addr, data, strb=0xF, order="together", gap=3):
        if order == "together":
            await self.aw_w(addr, data, strb)
        elif order == "aw_first":
            await self.aw(addr)
            await self.idle(gap, check_no_b=True)
            await self.w(data, strb)
        elif order == "w_first":
            await self.w(data, strb)
            await self.idle(gap, check_no_b=True)
            await self.aw(addr)
        else:
            raise ValueError(order)
        return await self.b()

    async def read(self, addr):
        b = self.bus
        self.ctx.set(b.araddr, addr)
        await self._hs([(b.arvalid, b.arready)])
        self.ctx.set(b.rready, 1)
        while True:
            valid, data, resp = await self.tick(b.rvalid, b.rdata, b.rresp)
            if valid:
                break
        self.ctx.set(b.rready, 0)
        return data, resp


def simulate(bench, regs=REGS, **kw):
    dut = Registers(regs, **kw)
    sim = Simulator(dut)
    sim.add_clock(1e-8)

    async def tb(ctx):
        await bench(ctx, dut, Master(ctx, dut))

    sim.add_testbench(tb)
    sim.run()


@pytest.mark.parametrize("order", ["aw_first", "w_first", "together"])
def test_write_orders(order):
    async def bench(ctx, dut, m):
        assert await m.read(addr_of("ctrl")) == (0x5A5, OKAY)
        for k, v in enumerate([0x123, 0xFFF, 0x000, 0xABC]):
            assert await m.write(addr_of("ctrl"), v | 0xF000, order=order, gap=k) == OKAY
            assert ctx.get(dut.ctrl) == v
            assert await m.read(addr_of("ctrl")) == (v, OKAY)
    simulate(bench)


def test_write_timing():
    """Both handshakes in cycle k: new value and ``bvalid`` in cycle k + 2; one read
    every cycle, data in cycle k + 1; a write every 2 cycles."""
    async def bench(ctx, dut, m):
        b = dut.bus
        k = await m.aw_w(addr_of("scale"), 0xDEADBEEF)
        assert m.cycle == k + 1 and not ctx.get(b.bvalid) and ctx.get(dut.scale) == 0
        assert not ctx.get(b.awready) and not ctx.get(b.wready)
        await m.tick()
        assert ctx.get(b.bvalid) and ctx.get(b.bresp) == OKAY
        assert ctx.get(dut.scale) == 0xDEADBEEF
        # bready high throughout: AW+W handshakes every other cycle
        ctx.set(b.bready, 1)
        cycles = [await m.aw_w(addr_of("scale"), v) for v in range(4)]
        assert [c - cycles[0] for c in cycles] == [0, 2, 4, 6]
        await m.idle(3)
        ctx.set(b.bready, 0)
        assert ctx.get(dut.scale) == 3
        ctx.set(b.rready, 1)
        ctx.set(b.arvalid, 1)
        got = []
        for a in [addr_of("scale"), addr_of("ctrl"), 0x0C, addr_of("scale")]:
            ctx.set(b.araddr, a)
            ready, = await m.tick(b.arready)
            assert ready
            got.append((ctx.get(b.rvalid), ctx.get(b.rdata), ctx.get(b.rresp)))
        ctx.set(b.arvalid, 0)
        assert got == [(1, 3, OKAY), (1, 0x5A5, OKAY), (1, 0, SLVERR), (1, 3, OKAY)]
    simulate(bench)


def test_b_backpressure():
    """A second write is taken while the first response waits, but performed only when
    that response is taken; neither response is lost."""
    async def bench(ctx, dut, m):
        b = dut.bus
        a = addr_of("scale")
        await m.aw_w(a, 1)
        await m.idle(1)
        assert ctx.get(b.bvalid) and ctx.get(dut.scale) == 1
        await m.aw_w(a, 2)
        await m.idle(4)
        assert ctx.get(b.bvalid) and ctx.get(dut.scale) == 1
        assert not ctx.get(b.awready) and not ctx.get(b.wready)
        ctx.set(b.bready, 1)
        await m.tick()
        ctx.set(b.bready, 0)
        assert ctx.get(b.bvalid) and ctx.get(dut.scale) == 2
        assert await m.b() == OKAY
        await m.idle(2)
        assert not ctx.get(b.bvalid)
        assert await m.write(0x0C, 3) == SLVERR
        assert ctx.get(dut.scale) == 2
    simulate(bench)


def test_ready_without_valid():
    """Idle slave: ``awready``, ``wready``, ``arready`` high, no response pending;
    ``arready`` drops only while a read response waits for ``rready``."""
    async def bench(ctx, dut, m):
        b = dut.bus
        await m.idle(2)
        assert ctx.get(b.awready) and ctx.get(b.wready) and ctx.get(b.arready)
        assert not ctx.get(b.bvalid) and not ctx.get(b.rvalid)
        ctx.set(b.araddr, 0)
        ctx.set(b.arvalid, 1)
        await m.tick()
        ctx.set(b.arvalid, 0)
        assert ctx.get(b.rvalid) and not ctx.get(b.arready)
        await m.idle(3)
        assert ctx.get(b.rvalid) and not ctx.get(b.arready)
        ctx.set(b.rready, 1)
        assert ctx.get(b.arready)
        await m.tick()
        assert not ctx.get(b.rvalid)
    simulate(bench)


def test_wstrb():
    async def bench(ctx, dut, m):
        a = addr_of("scale")
        assert await m.write(a, 0x11223344) == OKAY
        for strb, data, want in [(0b0001, 0xAAAAAAAA, 0x112233AA),
                                 (0b0110, 0x55667788, 0x116677AA),
                                 (0b1000, 0xCC000000, 0xCC6677AA),
                                 (0b0000, 0xFFFFFFFF, 0xCC6677AA),
                                 (0b1111, 0x01020304, 0x01020304)]:
            assert await m.write(a, data, strb) == OKAY
            assert await m.read(a) == (want, OKAY)
        # 12-bit rw: lane 1 holds bits 8..11 only
        assert await m.write(addr_of("ctrl"), 0xFFFFFF00, 0b0010) == OKAY
        assert await m.read(addr_of("ctrl")) == (0xFA5, OKAY)
        # wo: unselected lanes keep their value, the pulse comes anyway
        assert await m.write(addr_of("cmd"), 0x1234) == OKAY
        assert await m.write(addr_of("cmd"), 0xABCD, 0b0010) == OKAY
        assert ctx.get(dut.cmd) == 0xAB34
        # w1c: only lanes with the strobe clear
        ctx.set(dut.irq_set, 0xFF)
        await m.tick()
        ctx.set(dut.irq_set, 0)
        assert await m.write(addr_of("irq"), 0xFF, 0b0010) == OKAY
        assert await m.read(addr_of("irq")) == (0xFF, OKAY)
        assert await m.write(addr_of("irq"), 0x0F, 0b0001) == OKAY
        assert await m.read(addr_of("irq")) == (0xF0, OKAY)
    simulate(bench)


def test_ro_and_wo():
    async def bench(ctx, dut, m):
        ctx.set(dut.ident, 0x7A0F1057)
        ctx.set(dut.level, 0x1F)
        assert await m.read(addr_of("ident")) == (0x7A0F1057, OKAY)
        assert await m.read(addr_of("level")) == (0x1F, OKAY)
        assert await m.write(addr_of("ident"), 0) == OKAY
        assert await m.read(addr_of("ident")) == (0x7A0F1057, OKAY)
        pulses = []
        for v in [0x0001, 0xBEEF]:
            k = await m.aw_w(addr_of("cmd"), v)
            assert not ctx.get(dut.cmd_we)
            await m.tick()
            pulses.append((m.cycle - k, ctx.get(dut.cmd_we), ctx.get(dut.cmd)))
            assert await m.b() == OKAY
            assert not ctx.get(dut.cmd_we)
        assert pulses == [(2, 1, 0x0001), (2, 1, 0xBEEF)]
        assert await m.read(addr_of("cmd")) == (0, OKAY)
        assert ctx.get(dut.cmd) == 0xBEEF
    simulate(bench)


def test_w1c_race():
    async def bench(ctx, dut, m):
        a = addr_of("irq")
        assert await m.read(a) == (0, OKAY)
        ctx.set(dut.irq_set, 0b0000_0101)
        await m.tick()
        ctx.set(dut.irq_set, 0)
        assert await m.read(a) == (0b101, OKAY)
        assert await m.write(a, 0b100) == OKAY
        assert await m.read(a) == (0b001, OKAY)
        # set in the cycle the clear is performed (k + 1): set wins
        k = await m.aw_w(a, 0b001)
        ctx.set(dut.irq_set, 0b011)
        await m.tick()
        ctx.set(dut.irq_set, 0)
        assert m.cycle == k + 2
        assert await m.b() == OKAY
        assert await m.read(a) == (0b011, OKAY)
        # set in the handshake cycle k (one before the clear): clear wins
        ctx.set(dut.irq_set, 0b100)
        await m.aw_w(a, 0b111)
        ctx.set(dut.irq_set, 0)
        assert await m.b() == OKAY
        assert await m.read(a) == (0, OKAY)
        # set held through the whole write: stays set
        ctx.set(dut.irq_set, 0b1000_0000)
        assert await m.write(a, 0xFF, order="aw_first") == OKAY
        ctx.set(dut.irq_set, 0)
        assert await m.read(a) == (0x80, OKAY)
        # a write of 0 clears nothing
        assert await m.write(a, 0) == OKAY
        assert await m.read(a) == (0x80, OKAY)
    simulate(bench)


def test_unmapped():
    async def bench(ctx, dut, m):
        before = {r.name: ctx.get(getattr(dut, r.name)) for r in REGS if r.access != "ro"}
        for a in UNMAPPED:
            for order in ["together", "aw_first", "w_first"]:
                assert await m.write(a, 0xFFFFFFFF, order=order) == SLVERR
                assert not ctx.get(dut.cmd_we)
            assert await m.read(a) == (0, SLVERR)
        after = {r.name: ctx.get(getattr(dut, r.name)) for r in REGS if r.access != "ro"}
        assert after == before
        # the low address bits select nothing: any byte address within the word
        assert await m.read(addr_of("ctrl") + 3) == (0x5A5, OKAY)
        assert await m.write(addr_of("scale") + 2, 7) == OKAY
        assert await m.read(addr_of("scale")) == (7, OKAY)
    simulate(bench)


def test_read_during_write():
    """Reads and writes at once, the read path independent of the write path."""
    async def bench(ctx, dut, m):
        b = dut.bus
        ctx.set(b.awaddr, addr_of("scale"))
        ctx.set(b.wdata, 0x42)
        ctx.set(b.wstrb, 0xF)
        ctx.set(b.awvalid, 1)
        ctx.set(b.wvalid, 1)
        ctx.set(b.araddr, addr_of("scale"))
        ctx.set(b.arvalid, 1)
        ctx.set(b.rready, 1)
        await m.tick()
        ctx.set(b.awvalid, 0)
        ctx.set(b.wvalid, 0)
        assert ctx.get(b.rvalid) and ctx.get(b.rdata) == 0
        await m.tick()
        assert ctx.get(b.rvalid) and ctx.get(b.rdata) == 0
        await m.tick()
        ctx.set(b.arvalid, 0)
        assert ctx.get(b.rvalid) and ctx.get(b.rdata) == 0x42 and ctx.get(b.bvalid)
        assert await m.b() == OKAY
    simulate(bench)


def test_data_width_64():
    regs = (Reg("a", 0x00, "rw", 64), Reg("b", 0x08, "ro", 40))

    async def bench(ctx, dut, m):
        ctx.set(dut.b, 0xAB_1234_5678)
        assert await m.write(0x00, 0x0123_4567_89AB_CDEF, 0xFF) == OKAY
        assert await m.write(0x00, 0xFFFF_0000_0000_0000, 0xC0) == OKAY
        assert await m.read(0x00) == (0xFFFF_4567_89AB_CDEF, OKAY)
        assert await m.read(0x08) == (0xAB_1234_5678, OKAY)
        assert await m.read(0x10) == (0, SLVERR)
    simulate(bench, regs, addr_width=6, data_width=64)


# --- table validation, signature, register map -----------------------------------------


@pytest.mark.parametrize("regs,kw,match", [
    ([Reg("a", 0, "rw"), Reg("b", 0, "ro")], {}, "overlap at offset 0x0"),
    ([Reg("a", 2, "rw")], {}, "not a multiple of 4"),
    ([Reg("a", 4, "rw")], {"data_width": 64}, "not a multiple of 8"),
    ([Reg("a", 0, "rw", 33)], {}, "width 33 exceeds the data width 32"),
    ([Reg("a", 0, "rw"), Reg("a", 4, "ro")], {}, "duplicate register name 'a'"),
    ([Reg("a", 0x100, "rw")], {}, "beyond the 8-bit address space"),
    ([Reg("a", 0, "wo"), Reg("a_we", 4, "ro")], {}, "port 'a_we' collides"),
    ([Reg("bus", 0, "ro")], {}, "port 'bus' collides"),
    ([Reg("signature", 0, "ro")], {}, "collides with an attribute"),
    ([Reg("a", 0, "rw")], {"data_width": 16}, "32 or 64"),
])
def test_table_errors(regs, kw, match):
    with pytest.raises(ValueError, match=match):
        Registers(regs, **kw)


@pytest.mark.parametrize("kw,match", [
    ({"access": "rc"}, "access 'rc' is not one of"),
    ({"width": 0}, "width 0 is not a positive integer"),
    ({"init": 0x100, "width": 8}, "init 256 does not fit 8 unsigned bits"),
    ({"init": 1, "access": "w1c"}, "init is only for rw"),
    ({"name": "2x"}, "not a plain identifier"),
    ({"name": "if"}, "not a plain identifier"),
    ({"offset": -4}, "offset -4"),
    ({"doc": "two\nlines"}, "one line"),
])
def test_reg_errors(kw, match):
    args = {"name": "a", "offset": 0, "access": "rw", **kw}
    with pytest.raises(ValueError, match=match):
        Reg(**args)


def test_signature():
    s = AxiLiteSignature(addr_width=8)
    assert s == AxiLiteSignature(addr_width=8, data_width=32)
    assert s != AxiLiteSignature(addr_width=9)
    assert s != AxiLiteSignature(addr_width=8, data_width=64)
    assert repr(s) == "AxiLiteSignature(addr_width=8, data_width=32)"
    assert Shape.cast(s.members["wstrb"].shape).width == 4
    assert s.members["awready"].flow.name == "In"
    dut = Registers(REGS)
    assert dut.signature.members["bus"].signature == s.flip()
    ports = {n: (m.flow.name, Shape.cast(m.shape).width)
             for n, m in dut.signature.members.items() if n != "bus"}
    assert ports == {"ident": ("In", 32), "ctrl": ("Out", 12), "scale": ("Out", 32),
                     "cmd": ("Out", 16), "cmd_we": ("Out", 1), "irq": ("Out", 8),
                     "irq_set": ("In", 8), "level": ("In", 5)}
    text = runner.verilog(dut)
    for port, width in [("bus__awaddr", 8), ("bus__wstrb", 4), ("bus__rdata", 32),
                        ("ident", 32), ("ctrl", 12), ("cmd_we", 1), ("irq_set", 8)]:
        decl = f"[{width - 1}:0] {port};" if width > 1 else f" {port};"
        assert decl in text, port
    with pytest.raises(TypeError):
        AxiLiteSignature(8)


def test_register_map():
    text = register_map(REGS)
    lines = text.splitlines()
    assert lines[0] == "| Offset | Name | Access | Width | Reset | Description |"
    assert len(lines) == 2 + len(REGS)
    assert "| `0x04` | `ctrl` | rw | 12 | `0x5a5` | Control bits |" in lines
    assert "| `0x00` | `ident` | ro | 32 | - | Core identification |" in lines
    assert register_map(reversed(REGS)) == text


# --- cocotb + Verilator ----------------------------------------------------------------


def test_axi_lite_lint():
    runner.lint(Registers(REGS), name="axi-lite")


@pytest.mark.parametrize("pause", ["none", "random"])
def test_axi_lite_cocotb(pause):
    data = {"regs": [dataclasses.asdict(r) for r in REGS], "unmapped": list(UNMAPPED),
            "pause": pause, "seed": 7, "n_random": 1000}
    runner.run(Registers(REGS), name="axi-lite", test_module="test_axi_lite", data=data)
