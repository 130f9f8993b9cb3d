"""Sum of every field down a column of the window: the vertical half of a box filter."""

from __future__ import annotations

from amaranth.hdl import Module, Mux, Signal, Value
from amaranth.lib import data, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from .arith import sum_shape
from .layouts import element_layout

__all__ = ["ColumnSum"]


class ColumnSum(wiring.Component):
    """For every pixel ``(y, x)``, the sum of each field of ``elem`` over rows
    ``y - r .. y + r`` of column ``x`` (``r = size // 2``), zero outside the frame.

    A running sum: ``V(t, x) = V(t - 1, x) + e(t, x) - e(t - size, x)``, exact, with
    ``e`` zero outside the frame.  Two memories, each read one cycle before it is
    written at the same address: the last ``size`` rows of elements, as a circular
    buffer of ``size * width`` words (the oldest row is overwritten by the newest), and
    one column sum ``V`` per column (``width`` words).  Read latency 1 on both.  The
    ``r`` rows below the frame are generated without input at the end of each frame.
    Framing is regenerated from the frame size.

    Throughput: one beat per cycle; ``(height + r) * width`` steps per frame (``r *
    width`` input-only steps at the start, ``r * width`` output-only steps at the end).

    Parameters
    ----------
    size : int
        Window height, odd.
    elem : data.StructLayout
        Fields to sum.
    width, height : int
        Frame size (``width >= 2``).

    Attributes
    ----------
    i : In(stream.Signature(element_layout(elem)))
        Elements in raster order.
    o : Out(stream.Signature(element_layout(ColumnSum.sum_layout(elem, size))))
        Column sums, each field widened to hold ``size`` times its range.  Latency: the
        beat of ``(y, x)`` is valid 2 cycles after the input beat of ``(y + r, x)`` is
        taken (or generated below the frame).
    """

    def __init__(self, *, size: int, elem: data.StructLayout, width: int, height: int):
        if size < 3 or size % 2 == 0:
            raise ValueError(f"size must be odd and at least 3, got {size}")
        if width < 2 or height < 1:
            raise ValueError("frame must be at least 2 pixels wide and 1 high")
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
        elem, sums = self._elem, self.sum_layout(self._elem, self._size)

        m.submodules.history = rows = Memory(shape=elem, depth=n * w, init=[])
        m.submodules.sums = cols = Memory(shape=sums, depth=w, init=[])
        rows_rd, rows_wr = rows.read_port(), rows.write_port()
        cols_rd, cols_wr = cols.read_port(), cols.write_port()

        # Step counters: time row t (input row t, output row t - r), column x, and the
        # circular buffer's address of (t mod size, x).
        t = Signal(range(h + r))
        x = Signal(range(w))
        addr = Signal(range(n * w))
        need = t < h

        b_valid, b_out, b_sof, b_eol = Signal(), Signal(), Signal(), Signal()
        b_data = Signal(elem)
        b_first = Signal()     # t == 0: no previous column sum
        b_old = Signal()       # t >= size: the row leaving the window is inside the frame
        b_x = Signal(range(w))
        b_addr = Signal(range(n * w))

        out_free = ~self.o.valid | self.o.ready
        b_moves = b_valid & (~b_out | out_free)
        b_free = ~b_valid | b_moves
        step = b_free & (~need | self.i.valid)
        m.d.comb += [
            self.i.ready.eq(b_free & need),
            rows_rd.addr.eq(addr), rows_rd.en.eq(step),
            cols_rd.addr.eq(x), cols_rd.en.eq(step),
        ]

        with m.If(step):
            m.d.sync += [
                b_valid.eq(1),
                Value.cast(b_data).eq(Mux(need, Value.cast(self.i.payload.data), 0)),
                b_first.eq(t == 0),
                b_old.eq(t >= n),
                b_out.eq(t >= r),
                b_sof.eq((t == r) & (x == 0)),
                b_eol.eq(x == w - 1),
                b_x.eq(x),
                b_addr.eq(addr),
                addr.eq(Mux(addr == n * w - 1, 0, addr + 1)),
            ]
            with m.If(x == w - 1):
                m.d.sync += [x.eq(0), t.eq(Mux(t == h + r - 1, 0, t + 1))]
            with m.Else():
                m.d.sync += x.eq(x + 1)
        with m.Elif(b_moves):
            m.d.sync += b_valid.eq(0)

        new = Signal(sums)
        for name, _ in elem:
            prev = Mux(b_first, 0, cols_rd.data[name])
            leaving = Mux(b_old, rows_rd.data[name], 0)
            m.d.comb += new[name].eq(prev + b_data[name] - leaving)
        m.d.comb += [
            rows_wr.addr.eq(b_addr), rows_wr.en.eq(b_moves), rows_wr.data.eq(b_data),
            cols_wr.addr.eq(b_x), cols_wr.en.eq(b_moves), cols_wr.data.eq(new),
        ]
        with m.If(b_moves & b_out):
            m.d.sync += [self.o.valid.eq(1), self.o.payload.data.eq(new),
                         self.o.payload.sof.eq(b_sof), self.o.payload.eol.eq(b_eol)]
        with m.Elif(self.o.ready):
            m.d.sync += self.o.valid.eq(0)
        return m
