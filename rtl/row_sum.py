"""Sum of every field along a row of the window: the horizontal half of a box filter."""

from __future__ import annotations

from amaranth.hdl import Cat, Module, Mux, Signal, Value
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from .arith import sum_shape
from .layouts import element_layout

__all__ = ["RowSum"]


class RowSum(wiring.Component):
    """For every pixel ``(y, x)``, the sum of each field of ``elem`` over columns
    ``x - r .. x + r`` of row ``y`` (``r = size // 2``), zero outside the frame.

    A running sum: ``H(u) = H(u - 1) + V(u) - V(u - size)`` over a delay line of
    ``size`` elements (no reset and a single tap: shift-register LUTs); the output
    register is the sum itself.  The ``r`` columns right of the frame are generated
    without input.  Framing is regenerated from the frame size.

    Throughput: one beat per cycle; ``width + r`` steps per line.

    Parameters
    ----------
    size : int
        Window width, odd.
    elem : data.StructLayout
        Fields to sum.
    width, height : int
        Frame size.

    Attributes
    ----------
    i : In(stream.Signature(element_layout(elem)))
    o : Out(stream.Signature(element_layout(RowSum.sum_layout(elem, size))))
        Row sums, each field widened to hold ``size`` times its range.  Latency: the
        beat of ``(y, x)`` is valid 1 cycle after the input beat of ``(y, x + r)`` is
        taken (or generated).
    """

    def __init__(self, *, size: int, elem: data.StructLayout, width: int, height: int):
        if size < 3 or size % 2 == 0:
            raise ValueError(f"size must be odd and at least 3, got {size}")
        self._size, self._elem, self._width, self._height = size, elem, width, height
        super().__init__({
            "i": In(stream.Signature(element_layout(elem))),
            "o": Out(stream.Signature(element_layout(self.sum_layout(elem, size)))),
        })

    @staticmethod
    def sum_layout(elem: data.StructLayout, size: int) -> data.StructLayout:
        """Layout of the sums."""
        return data.StructLayout({name: sum_shape(f.shape, size) for name, f in elem})

    def elaborate(self, platform):
        m = Module()
        n, w, h = self._size, self._width, self._height
        r = n // 2
        elem = self._elem

        u = Signal(range(w + r))
        y = Signal(range(h))
        need = u < w
        out_free = ~self.o.valid | self.o.ready
        step = out_free & (~need | self.i.valid)
        m.d.comb += self.i.ready.eq(out_free & need)

        ew = elem.size
        line = Signal(ew * n, reset_less=True)      # line[k]: the element of step u - 1 - k
        new = Signal(elem)
        m.d.comb += Value.cast(new).eq(Mux(need, Value.cast(self.i.payload.data), 0))
        leaving = data.View(elem, line[ew * (n - 1):])
        acc = self.o.payload.data
        with m.If(step):
            m.d.sync += line.eq(Cat(Value.cast(new), line[:ew * (n - 1)]))
            for name, _ in elem:
                prev = Mux(u == 0, 0, acc[name])
                m.d.sync += acc[name].eq(prev + new[name] - Mux(u >= n, leaving[name], 0))
            m.d.sync += [
                self.o.valid.eq(u >= r),
                self.o.payload.sof.eq((y == 0) & (u == r)),
                self.o.payload.eol.eq(u == w - 1 + r),
            ]
            with m.If(u == w + r - 1):
                m.d.sync += [u.eq(0), y.eq(Mux(y == h - 1, 0, y + 1))]
            with m.Else():
                m.d.sync += u.eq(u + 1)
        with m.Elif(self.o.ready):
            m.d.sync += self.o.valid.eq(0)
        return m
