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

    ``grid_input``: the beats are the probe grid's already (the Gauss-first grid stage,
    :mod:`.gauss_first`): a frame of ``ceil(width / s) * ceil(height / s)`` beats, each
    passed, its camera position ``s`` times its grid position for the margin.

    Parameters
    ----------
    cfg : Config
    width, height : int
        The camera frame's (the core's) size.

    Attributes
    ----------
    i : In(stream.Signature(flow_layout(cfg)))
    o : Out(stream.Signature(flow_layout(cfg)))
    """

    def __init__(self, *, cfg: Config, width: int, height: int, grid_input: bool = False):
        self._cfg, self._width, self._height = cfg, width, height
        self._grid_input = grid_input
        lay = flow_layout(cfg)
        super().__init__({"i": In(stream.Signature(lay)), "o": Out(stream.Signature(lay))})

    def elaborate(self, platform):
        m = Module()
        w, h, mg = self._width, self._height, self._cfg.margin
        s = self._cfg.stride
        # the beat's camera position (bx, by): counted in raster order, or s times the
        # counted grid position
        cw, ch = (-(-w // s), -(-h // s)) if self._grid_input else (w, h)
        cx, cy = Signal(range(cw)), Signal(range(ch))
        bx, by = (cx * s, cy * s) if self._grid_input else (cx, cy)
        inside = Signal()
        m.d.comb += [inside.eq((bx >= mg) & (bx < w - mg) & (by >= mg) & (by < h - mg)),
                     self.o.valid.eq(self.i.valid), self.i.ready.eq(self.o.ready),
                     self.o.payload.eq(self.i.payload),
                     self.o.payload.ok_x.eq(self.i.payload.ok_x & inside),
                     self.o.payload.ok_y.eq(self.i.payload.ok_y & inside)]
        if s > 1 and not self._grid_input:
            on = Signal()
            m.d.comb += [on.eq(((bx % s) == 0) & ((by % s) == 0)),
                         self.o.valid.eq(self.i.valid & on),
                         self.i.ready.eq(self.o.ready | ~on),
                         self.o.payload.eol.eq(bx == (w - 1) // s * s)]
        with m.If(self.i.valid & self.i.ready):
            with m.If(cx == cw - 1):
                m.d.sync += [cx.eq(0), cy.eq(Mux(cy == ch - 1, 0, cy + 1))]
            with m.Else():
                m.d.sync += cx.eq(cx + 1)
        return m
