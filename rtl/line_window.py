"""Vertical neighbourhood of every pixel, over line buffers."""

from __future__ import annotations

from amaranth.hdl import Array, Cat, Module, Mux, Shape, Signal, Value, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.memory import Memory

from .bram import XC7_PORTS, slices
from .layouts import window_layout
from .raster import RasterScan, window_signature

__all__ = ["DEEPEST_UNBANKED", "LineWindow"]

#: Frames at most this wide keep their line memory in one :class:`~amaranth.lib.memory.
#: Memory` (a block RAM's 36-bit port: 1K words, one block deep at any width, its read
#: data registered); wider ones in banks (:meth:`LineWindow._banks`), where Yosys would
#: otherwise cascade blocks and select their outputs in LUTs (measured at 1280: RAMB18E1
#: of 512 x 36, three deep, every output into a LUT5).
DEEPEST_UNBANKED = XC7_PORTS[1][1]


class LineWindow(wiring.Component):
    """The column of ``size`` elements centred on each pixel, zero outside the frame.

    For every pixel ``(y, x)`` of a ``width`` x ``height`` frame, in raster order, one
    output beat carrying the elements at rows ``y - r .. y + r`` of column ``x``
    (``r = size // 2``); rows outside the frame read as zero (the model's zero padding).
    The ``size - 1`` previous lines are kept in one :class:`~amaranth.lib.memory.Memory`
    of ``width`` words, each word the column's ``size - 1`` elements (one read port,
    latency 1, its data registered before use (the block RAM's output register), and
    one write port on the same address when the beat leaves); wider than
    :data:`DEEPEST_UNBANKED`, in banks one block deep, each bank's read data registered
    and the banks' registers selected after it (the same cycles).

    The output of row ``y`` needs input row ``y + r``: the frame is walked by a
    :class:`~.raster.RasterScan` with ``pad_rows = r`` (``buffered=2``: the memory is
    read in the step's cycle), which generates the ``r`` zero rows below the frame without input,
    so a frame's last output beat leaves without waiting for the next frame.  Framing
    (``sof``, ``eol``) is regenerated from the frame size; the input's framing bits are
    not used.

    Throughput: one beat per cycle.  Per frame the stage takes ``(height + r) * width``
    steps: ``r * width`` input-only steps at the start, ``r * width`` output-only steps
    at the end.

    Parameters
    ----------
    size : int
        Window height: odd, at least 3.
    elem : shape or layout
        One element.
    width, height : int
        Frame size; ``width >= 3``, so that the memory's write of a column, as its beat
        leaves (at most two steps after its read), comes before the column is read
        again.

    Attributes
    ----------
    i : In(stream.Signature(element_layout(elem)))
        Elements, one per pixel in raster order; not taken while the rows below the
        frame are generated.
    o : Out(stream.Signature(window_layout(elem, size)))
        ``win[k]`` = row ``y - r + k``.  Latency: the beat of ``(y, x)`` is valid 3 cycles
        after the input beat of ``(y + r, x)`` is taken (or generated, below the frame).
    """

    def __init__(self, *, size: int, elem, width: int, height: int):
        self._size, self._elem, self._width, self._height = size, elem, width, height
        # Width 3 at least: a column's read must follow its write a row earlier (the
        # write leaves with the beat two steps after the read).
        super().__init__(window_signature(size=size, elem=elem, width=width, height=height,
                                          o=window_layout(elem, size), min_width=3))

    def elaborate(self, platform):
        m = Module()
        n, w, h = self._size, self._width, self._height
        r = n // 2
        elem = self._elem

        word = data.ArrayLayout(elem, n - 1)
        banked = w > DEEPEST_UNBANKED
        if not banked:
            m.submodules.lines = lines = Memory(shape=word, depth=w, init=[])
            rd = lines.read_port()
            wr = lines.write_port()

        m.submodules.scan = scan = RasterScan(elem=elem, width=w, height=h, pad_rows=r,
                                              buffered=2)
        wiring.connect(m, wiring.flipped(self.i), scan.i)
        b = scan.o.payload
        b_moves = scan.o.valid & scan.o.ready

        # Bit j: row t - j lies inside the frame (t = scan.row, the input row).
        inside = Signal(n, init=1)
        a_inside, b_inside = Signal(n), Signal(n)

        m.d.comb += [
            scan.o.ready.eq(~b.emit | ~self.o.valid | self.o.ready),
            *([] if banked else [rd.addr.eq(scan.col), rd.en.eq(scan.step)]),
        ]
        with m.If(scan.step):
            m.d.sync += a_inside.eq(inside)
            with m.If(scan.col == w - 1):
                with m.If(scan.row == h + r - 1):
                    m.d.sync += inside.eq(1)
                with m.Else():
                    m.d.sync += inside.eq(Cat(scan.row + 1 < h, inside[:-1]))

        if not banked:
            # The read registered as its step moves on: no logic after the memory's output.
            q = Signal.like(Value.cast(rd.data))
            with m.If(scan.advance):
                m.d.sync += [b_inside.eq(a_inside), q.eq(Value.cast(rd.data))]
            new = Value.cast(b.data)
            old = q
            ew = new.shape().width
            m.d.comb += [
                wr.addr.eq(b.col),
                wr.en.eq(b_moves),
                Value.cast(wr.data).eq(Cat(new, old[:ew * (n - 2)])),
            ]
        else:
            with m.If(scan.advance):
                m.d.sync += b_inside.eq(a_inside)
            new = Value.cast(b.data)
            ew = new.shape().width
            old = self._banks(m, Shape.cast(word).width, scan, new, b_moves, b.col,
                              ew * (n - 2))

        win = self.o.payload.win
        rows = [new] + [old[ew * (j - 1):ew * j] for j in range(1, n)]
        load = b_moves & b.emit
        scan.drive(m, self.o, load)
        with m.If(load):
            for j in range(n):
                m.d.sync += Value.cast(win[n - 1 - j]).eq(Mux(b_inside[j], rows[j], 0))
        return m

    def _banks(self, m, bits, scan, new, b_moves, b_col, keep):
        """The line memory of a frame wider than :data:`DEEPEST_UNBANKED` as
        :func:`~.bram.slices` of banks one block deep, each bank's read data registered as
        the step moves on (where the single memory's word is), the banks' registers
        selected after that, so no block's output feeds logic; the same cycles as one
        memory.  Returns the selected word (the previous lines); writes ``new`` (the
        beat's element) and the word's first ``keep`` bits when the beat moves."""
        w = self._width
        lo = 0
        old = Signal(bits)
        wdata = Signal(bits)
        for si, (sb, words) in enumerate(slices(bits, w)):
            nb = -(-w // words)
            abits = (words - 1).bit_length()
            qs = []
            for k in range(nb):
                d = max(2, min(words, w - k * words))
                mem = Memory(shape=unsigned(sb), depth=d, init=[])
                m.submodules[f"lines_s{si}_b{k}"] = mem
                rp, wp = mem.read_port(), mem.write_port()
                q = Signal(sb, name=f"lines_s{si}_q{k}")
                m.d.comb += [rp.addr.eq(scan.col[:abits]), rp.en.eq(scan.step),
                             wp.addr.eq(b_col[:abits]), wp.data.eq(wdata[lo:lo + sb]),
                             wp.en.eq(b_moves & ((b_col >> abits) == k))]
                with m.If(scan.advance):
                    m.d.sync += q.eq(rp.data)
                qs.append(q)
            sel_a = Signal(range(nb), name=f"lines_s{si}_sel_a")
            sel_b = Signal(range(nb), name=f"lines_s{si}_sel_b")
            with m.If(scan.step):
                m.d.sync += sel_a.eq(scan.col >> abits)
            with m.If(scan.advance):
                m.d.sync += sel_b.eq(sel_a)
            m.d.comb += old[lo:lo + sb].eq(Array(qs)[sel_b])
            lo += sb
        m.d.comb += wdata.eq(Cat(new, old[:keep]))
        return old
