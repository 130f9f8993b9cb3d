"""Sum of every field along a row of the window: the horizontal half of a box filter."""

from __future__ import annotations

from amaranth.hdl import Cat, Module, Mux, Signal, Value
from amaranth.lib import data, wiring

from .arith import sum_layout
from .layouts import element_layout
from .raster import RasterScan, window_signature

__all__ = ["RowSum"]


class RowSum(wiring.Component):
    """For every pixel ``(y, x)``, the sum of each field of ``elem`` over columns
    ``x - r .. x + r`` of row ``y`` (``r = size // 2``), zero outside the frame.

    A running sum: ``H(u) = H(u - 1) + V(u) - V(u - size)`` over a delay line of
    ``size`` elements (no reset and a single tap: shift-register LUTs); the output
    register is the sum itself, updated on every step of a :class:`~.raster.RasterScan`
    with ``pad_cols = r``: the ``r`` columns right of the frame are generated without
    input.  Framing is regenerated from the frame size.

    Throughput: one beat per cycle; a line takes ``width + r`` steps.

    Parameters
    ----------
    size : int
        Columns summed: odd, at least 3.
    elem : data.StructLayout
        Fields to sum: integers, signed or unsigned, each summed exactly.
    width, height : int
        Frame size: lines of ``width`` pixels, ``sof`` every ``height`` lines.

    Attributes
    ----------
    i : In(stream.Signature(element_layout(elem)))
        Elements in raster order.
    o : Out(stream.Signature(element_layout(RowSum.sum_layout(elem, size))))
        The sums along the rows (:func:`~.arith.sum_layout`: each field widened to
        hold ``size`` times its range).  Latency: the beat of ``(y, x)`` is valid 1
        cycle after the input beat of ``(y, x + r)`` is taken (or generated).
    """

    def __init__(self, *, size: int, elem: data.StructLayout, width: int, height: int):
        self._size, self._elem, self._width, self._height = size, elem, width, height
        super().__init__(window_signature(size=size, elem=elem, width=width, height=height,
                                          o=element_layout(sum_layout(elem, size))))

    sum_layout = staticmethod(sum_layout)

    def elaborate(self, platform):
        m = Module()
        n, elem = self._size, self._elem
        m.submodules.scan = scan = RasterScan(elem=elem, width=self._width,
                                              height=self._height, pad_cols=n // 2)
        wiring.connect(m, wiring.flipped(self.i), scan.i)
        m.d.comb += scan.o.ready.eq(~self.o.valid | self.o.ready)
        scan.drive(m, self.o, scan.step)

        u = scan.col
        ew = elem.size
        line = Signal(ew * n, reset_less=True)      # line[k]: the element of step u - 1 - k
        new = scan.o.payload.data
        leaving = data.View(elem, line[ew * (n - 1):])
        acc = self.o.payload.data
        with m.If(scan.step):
            m.d.sync += line.eq(Cat(Value.cast(new), line[:ew * (n - 1)]))
            for name, _ in elem:
                prev = Mux(u == 0, 0, acc[name])
                m.d.sync += acc[name].eq(prev + new[name] - Mux(u >= n, leaving[name], 0))
        return m
