"""Rules applied at frame boundaries: a run-time setting taken at a frame's first pixel
(:class:`FrameLatch`), the forest banks' switch (:class:`BankSwitch`), and which output
frames have a whole, well-formed window (:class:`FrameValidity`)."""

from __future__ import annotations

from amaranth.hdl import Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

__all__ = ["FrameLatch", "BankSwitch", "FrameValidity"]


class FrameLatch(wiring.Component):
    """A setting that changes only at a frame's first pixel.

    ``o`` is ``i`` in the cycle a frame's first pixel is taken (``sof_take``) and holds
    that value until the next one: a pixel in the middle of a frame always sees the value
    its frame's first pixel saw.

    Parameters
    ----------
    shape : the setting's shape
    init : its value from reset until the first frame

    Attributes
    ----------
    i : In(shape)
        The setting as written (may change at any time).
    sof_take : In(1)
        A frame's first pixel transfers this cycle.
    o : Out(shape)
        The setting in force for the pixel transferring this cycle.
    """

    def __init__(self, shape, *, init: int = 0):
        self._shape, self._init = shape, init
        super().__init__({"i": In(shape), "sof_take": In(1), "o": Out(shape)})

    def elaborate(self, platform):
        m = Module()
        live = Signal(self._shape, init=self._init)
        m.d.comb += self.o.eq(Mux(self.sof_take, self.i, live))
        with m.If(self.sof_take):
            m.d.sync += live.eq(self.i)
        return m


class BankSwitch(wiring.Component):
    """The forest's two node-memory banks: pixels walk the active one, the write port
    writes the other.

    A commit sets ``pending``; the banks flip at the first pixel of the next frame that
    enters the forest (``sof`` with ``take``), the pixel that flips walking the new bank
    already (the forest latches the bank per pixel, so pixels in flight keep theirs).  A
    flip wins over a commit in the same cycle.  A word may be written only while no
    commit is pending and no pixel in flight walks the inactive bank (``writable``);
    otherwise it is dropped (``dropped`` for that cycle).

    Attributes
    ----------
    commit, wr_en : In(1)
        Commit request; a node word offered for writing.
    sof, take : In(1)
        The forest input's ``sof`` and its transfer.
    bank_busy : In(2)
        Per bank: a pixel in flight walks it.
    bank, wr_bank, wr_en_o : Out(1)
        The bank for the pixel at the forest input; the bank written; the write enable
        passed on.
    active, pending, writable, dropped : Out(1)
    """

    def __init__(self):
        super().__init__({
            "commit": In(1), "wr_en": In(1), "sof": In(1), "take": In(1), "bank_busy": In(2),
            "bank": Out(1), "wr_bank": Out(1), "wr_en_o": Out(1),
            "active": Out(1), "pending": Out(1), "writable": Out(1), "dropped": Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        active, pending = Signal(), Signal()
        flip = pending & self.sof
        inactive_busy = Mux(active, self.bank_busy[0], self.bank_busy[1])
        writable = ~pending & ~inactive_busy
        m.d.comb += [self.bank.eq(active ^ flip), self.wr_bank.eq(~active),
                     self.wr_en_o.eq(self.wr_en & writable),
                     self.dropped.eq(self.wr_en & ~writable),
                     self.active.eq(active), self.pending.eq(pending),
                     self.writable.eq(writable)]
        with m.If(self.commit):
            m.d.sync += pending.eq(1)
        with m.If(self.take & flip):
            m.d.sync += [active.eq(~active), pending.eq(0)]
        return m


class FrameValidity(wiring.Component):
    """Which output frames lack a whole, well-formed window of ``nt`` input frames.

    Frames ``0 .. nt - 2`` after reset have no whole window.  When input frame ``n`` is
    found malformed, output frames up to ``n + nt - 1`` are bad from the next cycle on.
    Frame indices are counted mod 2**16 (a few frames are in flight at most), output
    frame ``k`` against the last bad one.

    Attributes
    ----------
    frame_start : In(1)
        An input frame's first pixel enters.
    error : In(1)
        The framer found a malformation this cycle (in the frame begun last, or, for a
        stray beat after a frame, the frame just ended).
    sof, take : In(1)
        The output beat's ``sof``, and its transfer.
    bad : Out(1)
        The output beat belongs to a frame without a whole, well-formed window.
    """

    def __init__(self, *, nt: int):
        self._nt = nt
        super().__init__({"frame_start": In(1), "error": In(1), "sof": In(1), "take": In(1),
                          "bad": Out(1)})

    def elaborate(self, platform):
        m = Module()
        nt = self._nt
        in_frame = Signal(16)       # index of the newest input frame begun (valid once begun)
        out_next = Signal(16)       # index the next output frame will have
        out_cur = Signal(16)        # index of the output frame in progress
        until = Signal(16, init=(nt - 2) % (1 << 16))
        with m.If(self.frame_start):
            m.d.sync += in_frame.eq(in_frame + 1)
        with m.If(self.error):
            m.d.sync += until.eq(in_frame + self.frame_start + nt - 2)
        frame_idx = Mux(self.sof, out_next, out_cur)
        m.d.comb += self.bad.eq(~(until - frame_idx)[15])
        with m.If(self.take & self.sof):
            m.d.sync += [out_cur.eq(out_next), out_next.eq(out_next + 1)]
        return m
