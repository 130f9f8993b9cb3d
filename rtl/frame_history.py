"""Frame history: the last ``nt - 1`` frames of DoG words, one memory per frame slot."""

from __future__ import annotations

from amaranth.hdl import EnableInserter, Module, Mux, Signal
from amaranth.lib import data, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from tauflow.model.config import Config

from .layouts import shape_of

__all__ = ["FrameHistory"]


class FrameHistory(wiring.Component):
    """The ``cfg.nt``-frame window of each pixel: its ``nt - 1`` stored older words and
    the new one.

    ``nt - 1`` memories (banks) of ``width * height`` words of ``cfg.fx.dog``, one word
    per pixel, hold the last ``nt - 1`` frames; frame ``n`` lives in bank
    ``n mod (nt - 1)`` (the circular frame index), so the bank the new frame overwrites
    is the one holding the oldest stored frame.  For each pixel taken, every bank is
    read at the pixel's address and the new word is written into the oldest frame's
    bank in the same cycle; the banks' words are rotated into age order into a
    register.  Pixel addresses and the frame index follow from the frame size (a
    counter of the pixels taken); ``sof`` is not looked at.

    Memory (:meth:`memory_bits`): ``(nt - 1) * width * height * cfg.fx.dog.width``
    bits.  Each bank has one synchronous read port (latency 1 cycle,
    not transparent: a read of the address written in the same cycle returns the old
    word, the one of the oldest frame) and one write port.

    Parameters
    ----------
    cfg : Config
    width, height : int
        Frame size.

    Attributes
    ----------
    en : In(1)
        Advance: every register holds while low (the consumer's pipeline enable).
    take : In(1)
        A pixel is taken this cycle (only together with ``en``).
    word : In(shape_of(cfg.fx.dog))
        Its DoG code (signed, ``cfg.fx.dog``).
    window : Out(ArrayLayout(shape_of(cfg.fx.dog), cfg.nt))
        The pixel's ``nt`` words, oldest first, ``window[nt - 1]`` the new word.
        Latency: valid 2 advancing cycles after ``take`` (read port, rotation register),
        held until 2 advancing cycles after the next ``take``.
    valid : Out(1)
        High for the one advancing cycle in which ``window`` first shows a new pixel.
    full : Out(1)
        With ``window``: all ``nt`` words are of input frames (``nt - 1`` complete frames
        were taken before this pixel's frame since reset).
    """

    def __init__(self, *, cfg: Config, width: int, height: int):
        if cfg.nt < 2:
            raise ValueError("the frame history needs nt >= 2")
        self._cfg, self._width, self._height = cfg, width, height
        self._word = shape_of(cfg.fx.dog)
        super().__init__({
            "en": In(1),
            "take": In(1),
            "word": In(self._word),
            "window": Out(data.ArrayLayout(self._word, cfg.nt)),
            "valid": Out(1),
            "full": Out(1),
        })

    @staticmethod
    def memory_bits(*, cfg: Config, width: int, height: int) -> int:
        """Bits of the frame history for a ``width`` x ``height`` frame."""
        return (cfg.nt - 1) * width * height * cfg.fx.dog.width

    def elaborate(self, platform):
        m = Module()
        dp = Module()
        nt = self._cfg.nt
        banks = nt - 1
        pixels = self._width * self._height

        addr = Signal(range(pixels))
        cur = Signal(range(banks))
        seen = Signal(range(banks + 1))
        end = addr == pixels - 1
        with dp.If(self.take):
            dp.d.sync += addr.eq(Mux(end, 0, addr + 1))
            with dp.If(end):
                dp.d.sync += cur.eq(Mux(cur == banks - 1, 0, cur + 1))
                with dp.If(seen != banks):
                    dp.d.sync += seen.eq(seen + 1)

        reads = []
        for k in range(banks):
            mem = Memory(shape=self._word, depth=pixels, init=[])
            m.submodules[f"bank{k}"] = mem
            wp = mem.write_port()
            rp = mem.read_port()
            m.d.comb += [
                wp.addr.eq(addr), wp.data.eq(self.word),
                wp.en.eq(self.take & (cur == k)),
                rp.addr.eq(addr), rp.en.eq(self.take),
            ]
            reads.append(rp.data)

        # Stage 1 (read port): the new word, the oldest frame's bank and the fill state
        # of the pixel just taken, loaded with it.
        new1 = Signal(self._word)
        cur1 = Signal(range(banks))
        full1 = Signal()
        v1 = Signal()
        dp.d.sync += v1.eq(self.take)
        with dp.If(self.take):
            dp.d.sync += [new1.eq(self.word), cur1.eq(cur), full1.eq(seen == banks)]

        # Stage 2: rotate the banks into age order (bank cur1 holds the oldest frame).
        with dp.Switch(cur1):
            for r in range(banks):
                with dp.Case(r):
                    dp.d.sync += [self.window[j].eq(reads[(r + j) % banks])
                                  for j in range(banks)]
        dp.d.sync += [self.window[nt - 1].eq(new1), self.valid.eq(v1),
                      self.full.eq(full1)]

        m.submodules.regs = EnableInserter(self.en)(dp)
        return m
