"""A line memory laid out on 7-series block RAMs so that every block's read data is
registered before any logic (the RAMB36E1's ``DO_REG``).

A deep memory is more than one block RAM deep: a synthesiser cascades blocks by address
and selects their read data through multiplexers, so the blocks' outputs feed logic and
their output registers stay unused (their clock-to-out without ``DO_REG`` is about three
times longer).  :class:`BankedMemory` does the cascade itself: the word is cut into
slices of a block's port widths (:data:`XC7_PORTS`: 72 bits for 512 words, 36 for 1K,
..., 1 for 32K), each slice kept in banks one block deep, every bank's read data
registered, and the banks' registered outputs selected after that register.
"""

from __future__ import annotations

from amaranth.hdl import Array, Cat, Module, Signal, unsigned
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

__all__ = ["XC7_PORTS", "slices", "BankedMemory"]

#: ``(bits, words)`` of a RAMB36E1's read port in simple dual-port mode, widest first.
XC7_PORTS = ((72, 512), (36, 1024), (18, 2048), (9, 4096), (4, 8192), (2, 16384),
             (1, 32768))


def slices(width: int, depth: int) -> list[tuple[int, int]]:
    """``(bits, words a bank)`` of each slice of a ``width``-bit word: full 72-bit slices
    while more than 36 bits remain, then one slice of the rest at the narrowest (so
    deepest) port that holds it.  A memory of at most 512 words is one bank (the synthesiser's choice of
    block RAM or LUT RAM stands)."""
    if depth <= XC7_PORTS[0][1]:
        return [(width, depth)]
    out, rest = [], width
    while rest > XC7_PORTS[1][0]:
        out.append((min(rest, XC7_PORTS[0][0]), XC7_PORTS[0][1]))
        rest -= out[-1][0]
    if rest:
        out.append((rest, max(d for b, d in XC7_PORTS if b >= rest)))
    return out


class BankedMemory(wiring.Component):
    """``depth`` words of ``width`` bits, one write port and one read port.

    Write: ``w_data`` at ``w_addr`` when ``w_en``.  Read: with ``en`` high, the word at
    ``r_addr`` is read by its blocks (one cycle) and registered in its bank's register
    (the next enabled cycle), so ``r_data`` shows it :attr:`LATENCY` = 2 enabled
    cycles after ``r_addr`` (``en`` low holds both stages); ``r_data`` is the selection among the
    banks' registers (combinational from them), for the caller to register again.  A read of the address being written returns the
    old word.  Memory: :func:`slices`, banks of ``words`` each, the last bank of a slice
    only as deep as it needs (2 words at least).
    """

    #: Enabled cycles from ``r_addr`` to its word on ``r_data``.
    LATENCY = 2

    def __init__(self, *, width: int, depth: int):
        self._width, self._depth = width, depth
        super().__init__({
            "w_addr": In(range(depth)), "w_data": In(width), "w_en": In(1),
            "r_addr": In(range(depth)), "en": In(1), "r_data": Out(width),
        })

    @property
    def banks(self) -> int:
        """Memories (banks of every slice)."""
        return sum(-(-self._depth // d) for _, d in slices(self._width, self._depth))

    def elaborate(self, platform):
        m = Module()
        lo = 0
        outs = []
        for si, (bits, words) in enumerate(slices(self._width, self._depth)):
            n = -(-self._depth // words)
            abits = (words - 1).bit_length()
            regs = []
            for b in range(n):
                # (at least 2 words: a memory of one has no address bits)
                d = max(2, min(words, self._depth - b * words))
                mem = Memory(shape=unsigned(bits), depth=d, init=[])
                m.submodules[f"s{si}_b{b}"] = mem
                wp, rp = mem.write_port(), mem.read_port(transparent_for=())
                sel_w = (self.w_addr >> abits) == b if n > 1 else 1
                m.d.comb += [wp.addr.eq(self.w_addr[:abits] if n > 1 else self.w_addr),
                             wp.data.eq(self.w_data[lo:lo + bits]),
                             wp.en.eq(self.w_en & sel_w),
                             rp.addr.eq(self.r_addr[:abits] if n > 1 else self.r_addr),
                             rp.en.eq(self.en)]
                q = Signal(bits, name=f"s{si}_q{b}")
                with m.If(self.en):
                    m.d.sync += q.eq(rp.data)
                regs.append(q)
            if n > 1:
                sel = [Signal(range(n), name=f"s{si}_sel{k}") for k in range(2)]
                with m.If(self.en):
                    m.d.sync += [sel[0].eq(self.r_addr >> abits), sel[1].eq(sel[0])]
                outs.append(Array(regs)[sel[1]])
            else:
                outs.append(regs[0])
            lo += bits
        m.d.comb += self.r_data.eq(Cat(*outs))
        return m
