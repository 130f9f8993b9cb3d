"""Vertical neighbourhood of every pixel, over line buffers."""

from __future__ import annotations

from amaranth.hdl import Cat, Module, Mux, Signal, Value
from amaranth.lib import data, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from .layouts import element_layout, window_layout

__all__ = ["LineWindow"]


class LineWindow(wiring.Component):
    """The column of ``size`` elements centred on each pixel, zero outside the frame.

    For every pixel ``(y, x)`` of a ``width`` x ``height`` frame, in raster order, one
    output beat carrying the elements at rows ``y - r .. y + r`` of column ``x``
    (``r = size // 2``); rows outside the frame read as zero (the model's zero padding).
    The ``size - 1`` previous lines are kept in one :class:`~amaranth.lib.memory.Memory`
    of ``width`` words, each word the column's ``size - 1`` elements (one read port,
    latency 1, and one write port on the same address one cycle later).

    The output of row ``y`` needs input row ``y + r``; for the last ``r`` rows of a frame
    the stage generates the zero rows below the frame itself, without input, so a frame's
    last output beat leaves without waiting for the next frame.  Framing (``sof``,
    ``eol``) is regenerated from the frame size; the input's framing bits are not used.

    Throughput: one beat per cycle.  Per frame the stage takes ``(height + r) * width``
    steps: ``r * width`` input-only steps at the start, ``r * width`` output-only steps
    at the end.

    Parameters
    ----------
    size : int
        Window height, odd.
    elem : shape or layout
        One element.
    width, height : int
        Frame size (``width >= 2``).

    Attributes
    ----------
    i : In(stream.Signature(element_layout(elem)))
        Elements in raster order.
    o : Out(stream.Signature(window_layout(elem, size)))
        ``win[k]`` = row ``y - r + k``.  Latency: the beat of ``(y, x)`` is valid 2 cycles
        after the input beat of ``(y + r, x)`` is taken (or generated, below the frame).
    """

    def __init__(self, *, size: int, elem, width: int, height: int):
        if size < 3 or size % 2 == 0:
            raise ValueError(f"size must be odd and at least 3, got {size}")
        if width < 2 or height < 1:
            raise ValueError("frame must be at least 2 pixels wide and 1 high")
        self._size, self._elem, self._width, self._height = size, elem, width, height
        super().__init__({
            "i": In(stream.Signature(element_layout(elem))),
            "o": Out(stream.Signature(window_layout(elem, size))),
        })

    def elaborate(self, platform):
        m = Module()
        n, w, h = self._size, self._width, self._height
        r = n // 2
        elem = self._elem

        m.submodules.lines = lines = Memory(shape=data.ArrayLayout(elem, n - 1), depth=w,
                                            init=[])
        rd = lines.read_port()
        wr = lines.write_port()

        # Step counters: time row t (input row t, output row t - r) and column x.
        t = Signal(range(h + r))
        x = Signal(range(w))
        # Bit j: row t - j lies inside the frame.
        inside = Signal(n, init=1)
        need = t < h

        b_valid = Signal()
        b_data = Signal(elem)
        b_inside = Signal(n)
        b_out = Signal()
        b_sof = Signal()
        b_eol = Signal()
        b_x = Signal(range(w))

        out_free = ~self.o.valid | self.o.ready
        b_moves = b_valid & (~b_out | out_free)
        b_free = ~b_valid | b_moves
        step = b_free & (~need | self.i.valid)

        m.d.comb += [
            self.i.ready.eq(b_free & need),
            rd.addr.eq(x),
            rd.en.eq(step),
        ]

        with m.If(step):
            m.d.sync += [
                b_valid.eq(1),
                Value.cast(b_data).eq(Mux(need, Value.cast(self.i.payload.data), 0)),
                b_inside.eq(inside),
                b_out.eq(t >= r),
                b_sof.eq((t == r) & (x == 0)),
                b_eol.eq(x == w - 1),
                b_x.eq(x),
            ]
            with m.If(x == w - 1):
                m.d.sync += x.eq(0)
                with m.If(t == h + r - 1):
                    m.d.sync += [t.eq(0), inside.eq(1)]
                with m.Else():
                    m.d.sync += [t.eq(t + 1), inside.eq(Cat(t + 1 < h, inside[:-1]))]
            with m.Else():
                m.d.sync += x.eq(x + 1)
        with m.Elif(b_moves):
            m.d.sync += b_valid.eq(0)

        old = Value.cast(rd.data)
        ew = Value.cast(b_data).shape().width
        m.d.comb += [
            wr.addr.eq(b_x),
            wr.en.eq(b_moves),
            Value.cast(wr.data).eq(Cat(Value.cast(b_data), old[:ew * (n - 2)])),
        ]

        win = self.o.payload.win
        rows = [Value.cast(b_data)] + [old[ew * (j - 1):ew * j] for j in range(1, n)]
        with m.If(b_moves & b_out):
            m.d.sync += self.o.valid.eq(1)
            for j in range(n):
                m.d.sync += Value.cast(win[n - 1 - j]).eq(Mux(b_inside[j], rows[j], 0))
            m.d.sync += [self.o.payload.sof.eq(b_sof), self.o.payload.eol.eq(b_eol)]
        with m.Elif(self.o.ready):
            m.d.sync += self.o.valid.eq(0)
        return m
