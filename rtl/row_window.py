"""Horizontal neighbourhood of every pixel, over a shift register."""

from __future__ import annotations

from amaranth.hdl import Cat, Const, Module, Value
from amaranth.lib import wiring

from .layouts import window_layout
from .raster import RasterScan, window_signature

__all__ = ["RowWindow"]


class RowWindow(wiring.Component):
    """The row of ``size`` elements centred on each pixel, zero outside the frame.

    For every pixel ``(y, x)`` of a ``width`` x ``height`` frame, in raster order, one
    output beat carrying the elements at columns ``x - r .. x + r`` of row ``y``
    (``r = size // 2``); columns outside the frame read as zero.  The output register is
    the shift register itself: it is cleared at the start of each line and shifts one
    element in per step of a :class:`~.raster.RasterScan` with ``pad_cols = r``, so the
    ``r`` zero columns right of the frame are shifted in without input.  Framing is
    regenerated from the frame size.

    Throughput: one beat per cycle, ``width + r`` steps per line.

    Parameters
    ----------
    size : int
        Window width: odd, at least 3.
    elem : shape or layout
        One element; outside the frame all its bits are zero.
    width, height : int
        Frame size, at least 1 x 1: lines of ``width`` pixels, ``sof`` every ``height``
        lines.

    Attributes
    ----------
    i : In(stream.Signature(element_layout(elem)))
        Elements in raster order; not taken while the ``r`` columns right of the frame
        are shifted in.
    o : Out(stream.Signature(window_layout(elem, size)))
        ``win[k]`` = column ``x - r + k``.  Latency: the beat of ``(y, x)`` is valid 1
        cycle after the input beat of ``(y, x + r)`` is taken (or generated).
    """

    def __init__(self, *, size: int, elem, width: int, height: int):
        self._size, self._elem, self._width, self._height = size, elem, width, height
        super().__init__(window_signature(size=size, elem=elem, width=width, height=height,
                                          o=window_layout(elem, size)))

    def elaborate(self, platform):
        m = Module()
        n = self._size
        m.submodules.scan = scan = RasterScan(elem=self._elem, width=self._width,
                                              height=self._height, pad_cols=n // 2)
        wiring.connect(m, wiring.flipped(self.i), scan.i)
        m.d.comb += scan.o.ready.eq(~self.o.valid | self.o.ready)
        scan.drive(m, self.o, scan.step)

        win = Value.cast(self.o.payload.win)
        new = Value.cast(scan.o.payload.data)
        ew = win.shape().width // n
        with m.If(scan.step):
            with m.If(scan.col == 0):
                m.d.sync += win.eq(Cat(Const(0, ew * (n - 1)), new))
            with m.Else():
                m.d.sync += win.eq(Cat(win[ew:], new))
        return m
