"""Sum of every field down a column of the window: the vertical half of a box filter."""

from __future__ import annotations

from amaranth.hdl import Module, Mux, Signal
from amaranth.lib import data, wiring
from amaranth.lib.memory import Memory

from .arith import sum_layout
from .layouts import element_layout
from .raster import RasterScan, window_signature

__all__ = ["ColumnSum"]


class ColumnSum(wiring.Component):
    """For every pixel ``(y, x)``, the sum of each field of ``elem`` over rows
    ``y - r .. y + r`` of column ``x`` (``r = size // 2``), zero outside the frame.

    A running sum: ``V(t, x) = V(t - 1, x) + e(t, x) - e(t - size, x)``, exact, with
    ``e`` zero outside the frame.  Two memories, each read in a step's cycle and
    written at the same address when that step's beat leaves: the last ``size`` rows of elements, as a circular
    buffer of ``size * width`` words (the oldest row is overwritten by the newest), and
    one column sum ``V`` per column (``width`` words).  Read latency 1 on both, and
    each read registered before use (the block RAM's output register).  The frame is
    walked by a :class:`~.raster.RasterScan` with ``pad_rows = r`` (``buffered=2``: the
    memories are read in the step's cycle): the ``r`` rows below the frame are
    generated without input at the end of each frame.  Framing is regenerated from the
    frame size.

    Throughput: one beat per cycle; ``(height + r) * width`` steps per frame (``r *
    width`` input-only steps at the start, ``r * width`` output-only steps at the end).

    Parameters
    ----------
    size : int
        Rows summed: odd, at least 3.
    elem : data.StructLayout
        Fields to sum.
    width, height : int
        Frame size (``width >= 3``, as for :class:`~.line_window.LineWindow`).

    Attributes
    ----------
    i : In(stream.Signature(element_layout(elem)))
        Elements in raster order.
    o : Out(stream.Signature(element_layout(ColumnSum.sum_layout(elem, size))))
        The sums down the columns (:func:`~.arith.sum_layout`).  Latency: the beat of
        ``(y, x)`` is valid 3 cycles after the input beat of ``(y + r, x)`` is taken
        (or generated below the frame).
    """

    def __init__(self, *, size: int, elem: data.StructLayout, width: int, height: int):
        self._size, self._elem, self._width, self._height = size, elem, width, height
        # Width 3 at least: a column's reads must follow its writes a row earlier (the
        # write leaves with the beat two steps after the read).
        super().__init__(window_signature(size=size, elem=elem, width=width, height=height,
                                          o=element_layout(sum_layout(elem, size)),
                                          min_width=3))

    sum_layout = staticmethod(sum_layout)

    def elaborate(self, platform):
        m = Module()
        n, w, h = self._size, self._width, self._height
        elem, sums = self._elem, sum_layout(self._elem, self._size)

        m.submodules.history = rows = Memory(shape=elem, depth=n * w, init=[])
        m.submodules.sums = cols = Memory(shape=sums, depth=w, init=[])
        rows_rd, rows_wr = rows.read_port(), rows.write_port()
        cols_rd, cols_wr = cols.read_port(), cols.write_port()

        m.submodules.scan = scan = RasterScan(elem=elem, width=w, height=h, pad_rows=n // 2,
                                              buffered=2)
        wiring.connect(m, wiring.flipped(self.i), scan.i)
        b = scan.o.payload
        b_moves = scan.o.valid & scan.o.ready

        # The circular buffer's address of (t mod size, x), t = scan.row the input row.
        addr = Signal(range(n * w))
        b_addr = Signal(range(n * w))
        b_first = Signal()     # t == 0: no previous column sum
        b_old = Signal()       # t >= size: the row leaving the window is inside the frame

        m.d.comb += [
            scan.o.ready.eq(~b.emit | ~self.o.valid | self.o.ready),
            rows_rd.addr.eq(addr), rows_rd.en.eq(scan.step),
            cols_rd.addr.eq(scan.col), cols_rd.en.eq(scan.step),
        ]
        a_first, a_old, a_addr = Signal(), Signal(), Signal(range(n * w))
        with m.If(scan.step):
            m.d.sync += [
                a_first.eq(scan.row == 0),
                a_old.eq(scan.row >= n),
                a_addr.eq(addr),
                addr.eq(Mux(addr == n * w - 1, 0, addr + 1)),
            ]
        # Both reads registered as their step moves on: no logic after a memory's output.
        q_rows, q_cols = Signal(elem), Signal(sums)
        with m.If(scan.advance):
            m.d.sync += [b_first.eq(a_first), b_old.eq(a_old), b_addr.eq(a_addr),
                         q_rows.eq(rows_rd.data), q_cols.eq(cols_rd.data)]

        new = Signal(sums)
        for name, _ in elem:
            prev = Mux(b_first, 0, q_cols[name])
            leaving = Mux(b_old, q_rows[name], 0)
            m.d.comb += new[name].eq(prev + b.data[name] - leaving)
        m.d.comb += [
            rows_wr.addr.eq(b_addr), rows_wr.en.eq(b_moves), rows_wr.data.eq(b.data),
            cols_wr.addr.eq(b.col), cols_wr.en.eq(b_moves), cols_wr.data.eq(new),
        ]
        load = b_moves & b.emit
        scan.drive(m, self.o, load)
        with m.If(load):
            m.d.sync += self.o.payload.data.eq(new)
        return m
