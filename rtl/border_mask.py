"""Border mask: the flow's validity cleared near the frame edge, where the filters saw
padding (:func:`tauflow.model.pipeline.inside_mask`); and the probe grid's sampling
(``Config.stride``, :meth:`tauflow.model.config.Config.grid`)."""

from __future__ import annotations

from amaranth.hdl import Module, Mux, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from tauflow.model.config import Config

from .layouts import flow_layout

__all__ = ["BorderMask"]


class BorderMask(wiring.Component):
    """``ok_x`` and ``ok_y`` cleared for pixels within ``cfg.margin`` of the frame edge;
    everything else passes unchanged.  At ``cfg.stride`` s > 1 only the probe-grid beats
    (column and row multiples of s) pass, ``eol`` set on each grid line's last one
    (column ``(width - 1) // s * s``): a frame of ``ceil(width / s) * ceil(height / s)``
    beats; the others are taken and dropped.

    Combinational (latency 0, one beat a cycle): ``o.valid = i.valid`` (and on the
    grid), ``i.ready = o.ready`` (or off the grid).  The beat's position comes from
    counting transfers in raster order from reset (the stream upstream is framed: every
    frame is ``width * height`` beats).

    Parameters
    ----------
    cfg : Config
    width, height : int

    Attributes
    ----------
    i : In(stream.Signature(flow_layout(cfg)))
    o : Out(stream.Signature(flow_layout(cfg)))
    """

    def __init__(self, *, cfg: Config, width: int, height: int):
        self._cfg, self._width, self._height = cfg, width, height
        lay = flow_layout(cfg)
        super().__init__({"i": In(stream.Signature(lay)), "o": Out(stream.Signature(lay))})

    def elaborate(self, platform):
        m = Module()
        w, h, mg = self._width, self._height, self._cfg.margin
        bx, by = Signal(range(w)), Signal(range(h))
        inside = Signal()
        s = self._cfg.stride
        m.d.comb += [inside.eq((bx >= mg) & (bx < w - mg) & (by >= mg) & (by < h - mg)),
                     self.o.valid.eq(self.i.valid), self.i.ready.eq(self.o.ready),
                     self.o.payload.eq(self.i.payload),
                     self.o.payload.ok_x.eq(self.i.payload.ok_x & inside),
                     self.o.payload.ok_y.eq(self.i.payload.ok_y & inside)]
        if s > 1:
            on = Signal()
            m.d.comb += [on.eq(((bx % s) == 0) & ((by % s) == 0)),
                         self.o.valid.eq(self.i.valid & on),
                         self.i.ready.eq(self.o.ready | ~on),
                         self.o.payload.eol.eq(bx == (w - 1) // s * s)]
        with m.If(self.i.valid & self.i.ready):
            with m.If(bx == w - 1):
                m.d.sync += [bx.eq(0), by.eq(Mux(by == h - 1, 0, by + 1))]
            with m.Else():
                m.d.sync += bx.eq(bx + 1)
        return m
