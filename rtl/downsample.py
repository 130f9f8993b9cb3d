"""Box downsampling in front of the DoG: a larger camera through a smaller core."""

from __future__ import annotations

from amaranth.hdl import Module, Mux, Signal, unsigned
from amaranth.lib import stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out
from amaranth.utils import exact_log2

from tauflow.model import fixed
from tauflow.model.config import Config

from .layouts import pixel_layout

__all__ = ["Downsample"]


class Downsample(wiring.Component):
    """Mean of each ``factor`` x ``factor`` block of pixels, bit for bit
    :func:`tauflow.model.fixed.downsample`: the block sum plus half the block, shifted
    right by ``2 log2(factor)`` (round half up).

    The horizontal sums of the block row in progress are kept in one
    :class:`~amaranth.lib.memory.Memory` of ``width / factor`` words (read port
    latency 1: the word of a block is read at the block's first pixel of each line and
    written back at its last); a block's pixel leaves with its last input pixel.

    Cycles per pixel: 1 per input pixel (``factor ** 2`` per output pixel).

    Parameters
    ----------
    cfg : Config
    width, height : int
        Input frame size, multiples of ``factor``.
    factor : 2 or 4 (1: no logic, the input passed on)

    Attributes
    ----------
    i : In(stream.Signature(pixel_layout(cfg)))
        Input pixels, ``width * height`` per frame (from the :class:`~.framer.Framer`).
    o : Out(stream.Signature(pixel_layout(cfg)))
        ``(width / factor) * (height / factor)`` pixels per frame, framing regenerated.
        Latency: 1 cycle after the block's last input pixel.
    """

    def __init__(self, *, cfg: Config, width: int, height: int, factor: int):
        self.check(width=width, height=height, factor=factor)
        self._cfg, self._width, self._height, self._factor = cfg, width, height, factor
        super().__init__({
            "i": In(stream.Signature(pixel_layout(cfg))),
            "o": Out(stream.Signature(pixel_layout(cfg))),
        })

    @staticmethod
    def check(*, width: int, height: int, factor: int):
        """Raise ``ValueError`` unless ``factor`` is supported and divides the frame."""
        if factor not in (1, 2, 4):
            raise ValueError(f"downsampling factor must be 1, 2 or 4, got {factor}")
        if width % factor or height % factor:
            raise ValueError(f"frame {width}x{height} is not a multiple of the "
                             f"downsampling factor {factor}")

    def elaborate(self, platform):
        m = Module()
        f = self._factor
        if f == 1:
            m.d.comb += [self.o.valid.eq(self.i.valid), self.o.payload.eq(self.i.payload),
                         self.i.ready.eq(self.o.ready)]
            return m
        cfg = self._cfg
        wo, ho = self._width // f, self._height // f
        pw = cfg.fx.pixel.width
        sum_shape = unsigned(pw + 2 * exact_log2(f))
        shift, rnd = fixed.downsample_shift(f)

        col = Signal(range(wo))
        phx = Signal(range(f))
        row = Signal(range(ho))
        phy = Signal(range(f))

        m.submodules.lines = lines = Memory(shape=sum_shape, depth=wo, init=[])
        rd = lines.read_port(transparent_for=())
        wr = lines.write_port()

        take = self.i.valid & self.i.ready
        m.d.comb += self.i.ready.eq(~self.o.valid | self.o.ready)
        with m.If(self.o.valid & self.o.ready):
            m.d.sync += self.o.valid.eq(0)

        hsum = Signal(unsigned(pw + exact_log2(f)))
        px = self.i.payload.pixel
        m.d.comb += [rd.addr.eq(col), rd.en.eq(take & (phx == 0))]
        # The block's earlier lines: the memory word (read at the block's first pixel).
        above = Mux(phy == 0, 0, rd.data)
        total = Signal(sum_shape)
        m.d.comb += total.eq(above + hsum + px)
        m.d.comb += [wr.addr.eq(col), wr.data.eq(total),
                     wr.en.eq(take & (phx == f - 1))]

        with m.If(take):
            m.d.sync += hsum.eq(Mux(phx == f - 1, 0, hsum + px))
            with m.If(phx == f - 1):
                m.d.sync += phx.eq(0)
                with m.If(phy == f - 1):
                    m.d.sync += [self.o.valid.eq(1),
                                 self.o.payload.pixel.eq((total + rnd) >> shift),
                                 self.o.payload.sof.eq((col == 0) & (row == 0)),
                                 self.o.payload.eol.eq(col == wo - 1)]
                with m.If(col == wo - 1):
                    m.d.sync += col.eq(0)
                    with m.If(phy == f - 1):
                        m.d.sync += phy.eq(0)
                        m.d.sync += row.eq(Mux(row == ho - 1, 0, row + 1))
                    with m.Else():
                        m.d.sync += phy.eq(phy + 1)
                with m.Else():
                    m.d.sync += col.eq(col + 1)
            with m.Else():
                m.d.sync += phx.eq(phx + 1)
        return m
