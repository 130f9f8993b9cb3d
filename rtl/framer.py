"""Input framing: exactly one well-formed frame of pixels per frame the camera starts."""

from __future__ import annotations

from amaranth.hdl import Module, Signal
from amaranth.lib import enum, stream, wiring
from amaranth.lib.wiring import In, Out

from tauflow.model.config import Config

from .layouts import pixel_layout

__all__ = ["Framer", "FrameError"]


class FrameError(enum.Flag, shape=4):
    """What a malformed input frame did (the status register's sticky bits)."""

    #: ``eol`` before the end of the line: the line is padded with zero pixels.
    SHORT_LINE = 1
    #: No ``eol`` on the line's last pixel: the rest of the line, up to and including
    #: its ``eol``, is dropped.
    LONG_LINE = 2
    #: ``sof`` before the frame's last pixel (too few lines, a short or zero-length
    #: frame): the frame is padded with zero pixels, then the new frame starts.
    EARLY_SOF = 4
    #: Pixels outside a frame (too many lines, or a stream starting without ``sof``):
    #: dropped.
    STRAY = 8


class Framer(wiring.Component):
    """Makes every input frame exactly ``width`` x ``height`` pixels, whatever arrives.

    The rest of the core counts pixels (its stages know the frame size), so this stage
    is the only one that looks at the input's framing.  A frame starts with a ``sof``
    beat; its pixels are passed on in order, with ``sof`` and ``eol`` regenerated from
    the position.  A malformed frame is mended (:class:`FrameError`: short lines and
    frames padded with zero pixels, excess pixels dropped), so the frame still yields
    exactly ``width * height`` beats, and ``error`` reports it: one cycle, with the
    kinds.  Input is never dropped while it fits the frame, and is back-pressured (not
    dropped) while padding.

    Cycles per pixel: 1 (the output register takes a beat every cycle it is free).

    Parameters
    ----------
    cfg : Config
    width, height : int
        Frame size.

    Attributes
    ----------
    i : In(stream.Signature(pixel_layout(cfg)))
        Camera pixels (``cfg.fx.pixel``) with the camera's ``sof`` (AXI4-Stream
        ``tuser``) and ``eol`` (``tlast``).
    o : Out(stream.Signature(pixel_layout(cfg)))
        ``width * height`` beats per frame, framing regenerated.  Latency: 1 cycle.
    error : Out(FrameError)
        Kinds of malformation seen this cycle (0 most cycles).
    frame_start : Out(1)
        A frame's first beat left on ``o`` this cycle.
    """

    def __init__(self, *, cfg: Config, width: int, height: int):
        if width < 2 or height < 1:
            raise ValueError("frame must be at least 2 pixels wide and 1 high")
        self._cfg, self._width, self._height = cfg, width, height
        super().__init__({
            "i": In(stream.Signature(pixel_layout(cfg))),
            "o": Out(stream.Signature(pixel_layout(cfg))),
            "error": Out(FrameError),
            "frame_start": Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        w, h = self._width, self._height

        x = Signal(range(w))
        y = Signal(range(h))
        active = Signal()          # inside a frame: (x, y) is the next pixel to emit
        pad_line = Signal()        # padding the rest of a short line
        pad_frame = Signal()       # padding the rest of a frame cut short by a sof
        skip = Signal()            # dropping the rest of a long line

        free = ~self.o.valid | self.o.ready
        with m.If(self.o.valid & self.o.ready):
            m.d.sync += self.o.valid.eq(0)
        m.d.sync += [self.error.eq(0), self.frame_start.eq(0)]
        m.d.comb += self.i.ready.eq(0)

        beat = self.i.payload
        last_x = x == w - 1
        last_y = y == h - 1

        def emit(pixel):
            """Emit the pixel at (x, y) and step; at the line's end start the next line
            (or close the frame)."""
            m.d.sync += [self.o.valid.eq(1), self.o.payload.pixel.eq(pixel),
                         self.o.payload.sof.eq((x == 0) & (y == 0)),
                         self.o.payload.eol.eq(last_x),
                         self.frame_start.eq((x == 0) & (y == 0))]
            with m.If(last_x):
                m.d.sync += [x.eq(0), pad_line.eq(0)]
                with m.If(last_y):
                    m.d.sync += [y.eq(0), active.eq(0), pad_frame.eq(0)]
                with m.Else():
                    m.d.sync += y.eq(y + 1)
            with m.Else():
                m.d.sync += x.eq(x + 1)

        with m.If(free):
            with m.If(pad_line | pad_frame):
                emit(0)
            with m.Elif(self.i.valid):
                with m.If(active & beat.sof & ((x != 0) | (y != 0))):
                    # Too few pixels in this frame: pad it; the sof beat waits.
                    m.d.sync += [pad_frame.eq(1), skip.eq(0),
                                 self.error.eq(FrameError.EARLY_SOF)]
                with m.Elif(skip & ~beat.sof):
                    m.d.comb += self.i.ready.eq(1)
                    with m.If(beat.eol):
                        m.d.sync += skip.eq(0)
                with m.Elif(~active & ~beat.sof):
                    m.d.comb += self.i.ready.eq(1)
                    m.d.sync += self.error.eq(FrameError.STRAY)
                with m.Else():
                    m.d.comb += self.i.ready.eq(1)
                    m.d.sync += skip.eq(0)
                    with m.If(beat.sof):
                        m.d.sync += [active.eq(1), x.eq(0), y.eq(0)]
                    emit(beat.pixel)
                    with m.If(last_x & ~beat.eol):
                        m.d.sync += [skip.eq(1), self.error.eq(FrameError.LONG_LINE)]
                    with m.If(~last_x & beat.eol):
                        m.d.sync += [pad_line.eq(1), self.error.eq(FrameError.SHORT_LINE)]
        return m
