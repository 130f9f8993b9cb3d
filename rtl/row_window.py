"""Horizontal neighbourhood of every pixel, over a shift register."""

from __future__ import annotations

from amaranth.hdl import Cat, Const, Module, Mux, Signal, Value
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from .layouts import element_layout, window_layout

__all__ = ["RowWindow"]


class RowWindow(wiring.Component):
    """The row of ``size`` elements centred on each pixel, zero outside the frame.

    For every pixel ``(y, x)`` of a ``width`` x ``height`` frame, in raster order, one
    output beat carrying the elements at columns ``x - r .. x + r`` of row ``y``
    (``r = size // 2``); columns outside the frame read as zero.  The output register is
    the shift register itself: it is cleared at the start of each line and shifts one
    element in per step; the ``r`` zero columns right of the frame are shifted in
    without input.  Framing is regenerated from the frame size.

    Throughput: one beat per cycle; ``width + r`` steps per line (``r`` input-only at
    the start, ``r`` output-only at the end).

    Parameters
    ----------
    size : int
        Window width, odd.
    elem : shape or layout
        One element.
    width, height : int
        Frame size.

    Attributes
    ----------
    i : In(stream.Signature(element_layout(elem)))
        Elements in raster order.
    o : Out(stream.Signature(window_layout(elem, size)))
        ``win[k]`` = column ``x - r + k``.  Latency: the beat of ``(y, x)`` is valid 1
        cycle after the input beat of ``(y, x + r)`` is taken (or generated).
    """

    def __init__(self, *, size: int, elem, width: int, height: int):
        if size < 3 or size % 2 == 0:
            raise ValueError(f"size must be odd and at least 3, got {size}")
        if width < 1 or height < 1:
            raise ValueError("empty frame")
        self._size, self._elem, self._width, self._height = size, elem, width, height
        super().__init__({
            "i": In(stream.Signature(element_layout(elem))),
            "o": Out(stream.Signature(window_layout(elem, size))),
        })

    def elaborate(self, platform):
        m = Module()
        n, w, h = self._size, self._width, self._height
        r = n // 2

        u = Signal(range(w + r))
        y = Signal(range(h))
        need = u < w
        out_free = ~self.o.valid | self.o.ready
        step = out_free & (~need | self.i.valid)
        m.d.comb += self.i.ready.eq(out_free & need)

        win = Value.cast(self.o.payload.win)
        new = Mux(need, Value.cast(self.i.payload.data), 0)
        ew = win.shape().width // n
        with m.If(step):
            with m.If(u == 0):
                m.d.sync += win.eq(Cat(Const(0, ew * (n - 1)), new))
            with m.Else():
                m.d.sync += win.eq(Cat(win[ew:], new))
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
