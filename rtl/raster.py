"""The padded raster scan under the window stages: positions, edge padding, framing."""

from __future__ import annotations

import functools
import operator

from amaranth.hdl import C, Module, Mux, Signal, Value
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from .layouts import element_layout, framed

__all__ = ["RasterScan", "window_signature"]


def window_signature(*, size: int, elem, width: int, height: int, o,
                     min_width: int = 1) -> dict:
    """Ports of a stage over the ``size`` elements around each pixel of a ``width`` x
    ``height`` frame: ``i`` takes elements of ``elem``, ``o`` gives beats of layout
    ``o``.  Raises :exc:`ValueError` unless ``size`` is odd and at least 3 and the frame
    is at least ``min_width`` wide and 1 high."""
    if size < 3 or size % 2 == 0:
        raise ValueError(f"size must be odd and at least 3, got {size}")
    if width < min_width or height < 1:
        raise ValueError(f"frame must be at least {min_width} wide and 1 high, "
                         f"got {width} x {height}")
    return {
        "i": In(stream.Signature(element_layout(elem))),
        "o": Out(stream.Signature(o)),
    }


class RasterScan(wiring.Component):
    """The steps of a raster scan over a frame padded below or right with zeros.

    A ``width`` x ``height`` frame is walked in raster order as ``(height + pad_rows)``
    rows of ``(width + pad_cols)`` steps ``(row, col)``, one frame after the other.  A
    step inside the frame (``row < height`` and ``col < width``) takes one input beat
    and carries its element; a step outside it (a *filler*) takes no input and carries
    zero, so the ``pad_rows`` rows below and the ``pad_cols`` columns right of the frame
    are zeros generated without input: a frame's last output does not wait for the next
    frame.

    A stage whose window reaches ``pad_rows`` rows down or ``pad_cols`` columns right of
    its pixel has the whole window when the scan is ``pad`` past that pixel: step
    ``(row, col)`` *emits* output pixel ``(row - pad_rows, col - pad_cols)`` when
    ``row >= pad_rows`` and ``col >= pad_cols``.  So every output pixel is emitted
    once, in raster order; the first ``pad_rows`` rows and the first ``pad_cols`` steps
    of each row are input-only, the fillers output-only.  Framing is regenerated from the
    frame size: ``sof`` on output pixel ``(0, 0)``, ``eol`` on output column
    ``width - 1``; the input's framing bits are not used.

    Throughput: one step per cycle; ``(height + pad_rows) * (width + pad_cols)`` steps
    per frame of ``width * height`` input beats.

    Parameters
    ----------
    elem : shape or layout
        One element.
    width, height : int
        Frame size.
    pad_rows, pad_cols : int
        Zero rows generated below the frame, zero columns right of each line.
    buffered : int
        Registers between the step and ``o``: 0 (``o`` is the step itself, latency 0), 1
        (latency 1; for a stage reading a memory addressed by :attr:`col` in the step's
        cycle and using its read data with the beat) or 2 (latency 2: the same, with the
        read data registered first, on :attr:`advance`, so that no logic follows the
        memory's output before a register).

    Attributes
    ----------
    i : In(stream.Signature(element_layout(elem)))
        Elements in raster order.  ``i.ready`` only on steps inside the frame.
    o : Out(stream.Signature(RasterScan.step_layout(elem, width + pad_cols)))
        One beat per step: ``data`` (the element, zero on fillers), ``emit``, ``sof``
        and ``eol`` (the emitted pixel's framing, meaningful with ``emit``) and
        ``col``.  Latency:
        ``buffered=0``, combinational (``o.valid`` is ``i.valid`` inside the frame,
        1 on fillers; the step is taken on ``o.valid & o.ready``); ``buffered=1``, the
        beat of the step taken in cycle ``k`` is on ``o`` from cycle ``k + 1``, and a
        step is taken when that register is empty or its beat leaves; ``buffered=2``,
        from cycle ``k + 2`` at the earliest, through a first register that moves on
        (:attr:`advance`) when the second is empty or its beat leaves.
    step : Out(1)
        A step is taken in this cycle.
    advance : Out(1)
        ``buffered=2``: the first register's beat moves into the second in this cycle
        (register the step's memory read data here); 0 otherwise.
    row : Out(range(height + pad_rows))
    col : Out(range(width + pad_cols))
        Position of the step on offer (the scan's counters, 0 after reset).
    """

    def __init__(self, *, elem, width: int, height: int, pad_rows: int = 0,
                 pad_cols: int = 0, buffered: int = 0):
        if width < 1 or height < 1:
            raise ValueError(f"empty frame: {width} x {height}")
        if int(buffered) not in (0, 1, 2):
            raise ValueError(f"buffered must be 0, 1 or 2 registers, got {buffered}")
        if pad_rows < 0 or pad_cols < 0:
            raise ValueError(f"padding must not be negative, got {pad_rows}, {pad_cols}")
        self._elem, self._width, self._height = elem, width, height
        self._pad_rows, self._pad_cols, self._buffered = pad_rows, pad_cols, int(buffered)
        super().__init__({
            "i": In(stream.Signature(element_layout(elem))),
            "o": Out(stream.Signature(self.step_layout(elem, width + pad_cols))),
            "step": Out(1),
            "advance": Out(1),
            "row": Out(range(height + pad_rows)),
            "col": Out(range(width + pad_cols)),
        })

    @staticmethod
    def step_layout(elem, cols: int) -> data.StructLayout:
        """One step: its element, whether it emits a pixel, that pixel's framing, its
        column (``cols`` steps a row)."""
        return framed({"data": elem, "emit": 1, "col": range(cols)})

    def drive(self, m: Module, o, load):
        """Drive ``o.valid``, ``o.payload.sof`` and ``o.payload.eol`` of a stage's output
        register from this scan's beat: loaded (``valid`` from ``emit``) when ``load``,
        otherwise ``valid`` cleared when ``o.ready``."""
        beat = self.o.payload
        with m.If(load):
            m.d.sync += [o.valid.eq(beat.emit), o.payload.sof.eq(beat.sof),
                         o.payload.eol.eq(beat.eol)]
        with m.Elif(o.ready):
            m.d.sync += o.valid.eq(0)

    def elaborate(self, platform):
        m = Module()
        w, h = self._width, self._height
        pr, pc = self._pad_rows, self._pad_cols
        row, col = self.row, self.col

        def all_of(*terms):
            terms = [t for t in terms if t is not None]
            return functools.reduce(operator.and_, terms) if terms else C(1)

        # Only the padded axes are compared: a counter never leaves its range.
        need = all_of(row < h if pr else None, col < w if pc else None)
        emit = all_of(row >= pr if pr else None, col >= pc if pc else None)
        beat = Signal(self.o.payload.shape())
        m.d.comb += [
            Value.cast(beat.data).eq(Mux(need, Value.cast(self.i.payload.data), 0)),
            beat.emit.eq(emit),
            beat.sof.eq((row == pr) & (col == pc)),
            beat.eol.eq(col == w - 1 + pc),
            beat.col.eq(col),
        ]

        if self._buffered == 2:
            first = Signal(self.o.payload.shape())
            first_valid = Signal()
            m.d.comb += self.advance.eq(first_valid & (~self.o.valid | self.o.ready))
            free = ~first_valid | self.advance
            with m.If(self.advance):
                m.d.sync += [self.o.valid.eq(1), self.o.payload.eq(first)]
            with m.Elif(self.o.ready):
                m.d.sync += self.o.valid.eq(0)
            with m.If(self.step):
                m.d.sync += [first_valid.eq(1), first.eq(beat)]
            with m.Elif(self.advance):
                m.d.sync += first_valid.eq(0)
        elif self._buffered:
            free = ~self.o.valid | self.o.ready
            with m.If(self.step):
                m.d.sync += [self.o.valid.eq(1), self.o.payload.eq(beat)]
            with m.Elif(self.o.ready):
                m.d.sync += self.o.valid.eq(0)
        else:
            free = self.o.ready
            m.d.comb += [self.o.valid.eq(~need | self.i.valid), self.o.payload.eq(beat)]
        m.d.comb += [
            self.i.ready.eq(free & need),
            self.step.eq(free & (~need | self.i.valid)),
        ]

        with m.If(self.step):
            with m.If(col == w + pc - 1):
                m.d.sync += [col.eq(0), row.eq(Mux(row == h + pr - 1, 0, row + 1))]
            with m.Else():
                m.d.sync += col.eq(col + 1)
        return m
