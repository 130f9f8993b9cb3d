"""Difference of Gaussians: the first stage of the core."""

from __future__ import annotations

from amaranth.hdl import Module
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from tauflow.model import fixed
from tauflow.model.config import Config

from .fir import SymmetricFir, fir_schedule
from .layouts import dog_layout, pixel_layout, shape_of
from .line_window import LineWindow
from .row_window import RowWindow
from .streams import queue

__all__ = ["DoG"]


class DoG(wiring.Component):
    """DoG codes of 8-bit frames, bit for bit :func:`tauflow.model.fixed.dog`.

    Separable, as the model: the vertical Gaussians ``g1`` and ``g2``
    (``fixed.taps(cfg).dog1`` / ``.dog2``) over ``dog_size - 1`` line buffers
    (:class:`~.line_window.LineWindow`) give two ``cfg.fx.dog_mid`` values per pixel
    (rounded by ``shifts["dog_mid"]``, saturated); the horizontal ``g1`` and ``g2`` over a
    shift register (:class:`~.row_window.RowWindow`) are accumulated as one difference,
    rounded by ``shifts["dog"]`` and saturated to ``cfg.fx.dog``.  Each direction is a
    :class:`~.fir.SymmetricFir` with ``mults`` multipliers: pairs sharing a coefficient
    are pre-added and zero taps are skipped, so each direction does
    ``T = nonzero(g1 half) + nonzero(g2 half)`` products per pixel.

    Cycles per pixel: ``cycles = ceil(T / mults)`` (``mults=1``: ``T``, 2 multipliers in
    all; ``mults=T``: 1, ``2 T`` multipliers), plus per
    frame about ``(dog_size // 2) * (width + height)`` cycles of line/frame padding.

    Parameters
    ----------
    cfg : Config
    width, height : int
        Frame size.
    mults : int
        Multipliers per direction (vertical, horizontal).

    Attributes
    ----------
    i : In(stream.Signature(pixel_layout(cfg)))
        Pixels (``cfg.fx.pixel``, unsigned 8 bits) in raster order.
    o : Out(stream.Signature(dog_layout(cfg)))
        DoG codes (``cfg.fx.dog``, signed Q7.4), one per pixel in raster order, with
        ``sof`` / ``eol``.  Latency: pixel ``(y, x)`` needs input pixel
        ``(y + r, x + r)`` (``r = dog_size // 2``; zeros generated beyond the frame);
        at one cycle per pixel it leaves :meth:`min_latency` cycles after that input
        (up to ``2 r`` more next to padding steps).  With fewer multipliers both filters
        take ``cycles`` per pixel and the delay grows with them.
    """

    def __init__(self, *, cfg: Config, width: int, height: int, mults: int = 1):
        self._cfg, self._width, self._height, self._mults = cfg, width, height, mults
        self._vout, self._hout = self._outputs(cfg)
        self._cycles = self.cycles_per_pixel(cfg=cfg, mults=mults)
        super().__init__({
            "i": In(stream.Signature(pixel_layout(cfg))),
            "o": Out(stream.Signature(dog_layout(cfg))),
        })

    @staticmethod
    def _outputs(cfg):
        tp = fixed.taps(cfg)
        return [[(0, tp.dog1)], [(0, tp.dog2)]], [[(0, tp.dog1), (1, -tp.dog2)]]

    @staticmethod
    def cycles_per_pixel(*, cfg: Config, mults: int = 1) -> int:
        """Cycles per pixel of a DoG with ``mults`` multipliers per direction (without
        the padding steps)."""
        return max(fir_schedule(size=cfg.dog_size, outputs=o, mults=mults)[0]
                   for o in DoG._outputs(cfg))

    @staticmethod
    def min_latency(*, mults: int = 1) -> int:
        """Cycles from the input transfer of pixel ``(y + r, x + r)`` to the output
        transfer of ``(y, x)`` when input-bound (one cycle per pixel, no stalls):
        line window 3, vertical FIR ``6 + ceil(log2(mults))``, FIFO 2, row window 1,
        horizontal FIR ``6 + ceil(log2(mults))`` (:attr:`~.fir.SymmetricFir.latency`)."""
        return 2 * (6 + max(mults - 1, 0).bit_length()) + 6

    @property
    def cycles(self) -> int:
        """Cycles per pixel (without the padding steps)."""
        return self._cycles

    def elaborate(self, platform):
        m = Module()
        cfg, fx, n = self._cfg, self._cfg.fx, self._cfg.dog_size
        sh = fixed.shifts(cfg)
        w, h = self._width, self._height
        m.submodules.vwin = vwin = LineWindow(
            size=n, elem=data.ArrayLayout(shape_of(fx.pixel), 1), width=w, height=h)
        m.submodules.vfir = vfir = SymmetricFir(
            size=n, shape=shape_of(fx.pixel), channels=1, outputs=self._vout,
            shift=sh["dog_mid"], fmt=fx.dog_mid, mults=self._mults)
        m.submodules.hwin = hwin = RowWindow(
            size=n, elem=data.ArrayLayout(shape_of(fx.dog_mid), 2), width=w, height=h)
        m.submodules.hfir = hfir = SymmetricFir(
            size=n, shape=shape_of(fx.dog_mid), channels=2, outputs=self._hout,
            shift=sh["dog"], fmt=fx.dog, mults=self._mults)

        m.d.comb += [
            vwin.i.valid.eq(self.i.valid),
            vwin.i.payload.data[0].eq(self.i.payload.pixel),
            self.i.ready.eq(vwin.i.ready),
        ]
        wiring.connect(m, vwin.o, vfir.i)
        # The horizontal window takes no input while it emits the r padding columns of a
        # line (r * cycles cycles); the vertical filter keeps going into this FIFO, so the
        # next line's first r columns are waiting when the line starts.
        m.submodules.gap = gap = queue(vfir.o.payload.shape(), n // 2 + 2)
        m.d.comb += [
            gap.w_data.eq(vfir.o.payload.as_value()),
            gap.w_en.eq(vfir.o.valid),
            vfir.o.ready.eq(gap.w_rdy),
            hwin.i.payload.eq(gap.r_data),
            hwin.i.valid.eq(gap.r_rdy),
            gap.r_en.eq(hwin.i.ready),
        ]
        wiring.connect(m, hwin.o, hfir.i)
        m.d.comb += [
            self.o.valid.eq(hfir.o.valid),
            self.o.payload.dog.eq(hfir.o.payload.data[0]),
            self.o.payload.sof.eq(hfir.o.payload.sof),
            self.o.payload.eol.eq(hfir.o.payload.eol),
            hfir.o.ready.eq(self.o.ready),
        ]
        return m
