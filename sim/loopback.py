"""A two-register stream pipeline that adds one to a field: the simulation
infrastructure's own test subject (``tests/test_sim.py``), and an example of a stage."""

from __future__ import annotations

from amaranth.hdl import Module, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

__all__ = ["LAYOUT", "Loopback"]

#: Payload: a signed field, an array and a flag (nested, to exercise the codec).
LAYOUT = data.StructLayout({"a": signed(9), "b": data.ArrayLayout(unsigned(5), 3),
                            "last": 1})


class Loopback(wiring.Component):
    """Two pipeline registers; ``o.a = i.a + 1`` (wrapping), the rest passed through.

    Latency 2 cycles, one beat per cycle, ``i.ready`` depends on ``o.ready``.
    """

    def __init__(self):
        super().__init__({"i": In(stream.Signature(LAYOUT)),
                          "o": Out(stream.Signature(LAYOUT))})

    def elaborate(self, platform):
        m = Module()
        r1 = Signal(LAYOUT)
        v1 = Signal()
        move2 = ~self.o.valid | self.o.ready
        move1 = ~v1 | move2
        m.d.comb += self.i.ready.eq(move1)
        with m.If(move1):
            m.d.sync += v1.eq(self.i.valid)
            with m.If(self.i.valid):
                m.d.sync += r1.eq(self.i.payload)
        with m.If(move2):
            m.d.sync += self.o.valid.eq(v1)
            with m.If(v1):
                m.d.sync += [self.o.payload.eq(r1), self.o.payload.a.eq(r1.a + 1)]
        return m
