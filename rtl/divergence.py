"""Divergence of the flow: central differences over a 3 x 3 neighbourhood."""

from __future__ import annotations

from amaranth.hdl import Module, Mux
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from tauflow.model.config import Config

from .layouts import div2_layout, flow_layout, shape_of
from .line_window import LineWindow
from .row_window import RowWindow

__all__ = ["Divergence"]


class Divergence(wiring.Component):
    """``2 div`` per pixel, bit for bit :func:`tauflow.model.fixed.divergence`.

    ``div2 = vx(x+1) - vx(x-1) + vy(y+1) - vy(y-1)`` in flow codes, valid iff the four
    neighbours are valid; the frame edge is invalid (neighbours outside the frame are
    zero padding, which is invalid); ``div2 = 0`` where invalid.  The 3 x 3 neighbourhood
    comes from a :class:`~.line_window.LineWindow` (two line buffers) and a
    :class:`~.row_window.RowWindow`; one register stage of adders follows.

    Cycles per pixel: 1 (plus one padding line per frame and one padding column per
    line).

    Parameters
    ----------
    cfg : Config
    width, height : int
        Frame size.

    Attributes
    ----------
    i : In(stream.Signature(flow_layout(cfg)))
        ``vx``, ``vy`` (``cfg.fx.flow``, signed Q4.5 pixels/frame by default) and their validity.
    o : Out(stream.Signature(div2_layout(cfg)))
        ``div2`` (signed, flow codes, exact: ``2 div`` in units of ``2**-flow.frac``
        per frame) and ``ok``.  Latency: without stalls, the output transfer of pixel
        ``(y, x)`` comes :attr:`LATENCY` = 5 cycles after the input transfer of
        ``(y + 1, x + 1)`` (6 next to a padding step; zeros are generated past the
        frame's edge).
    """

    #: Cycles from input ``(y + 1, x + 1)`` to output ``(y, x)``, no stalls.
    LATENCY = 5

    def __init__(self, *, cfg: Config, width: int, height: int):
        self._cfg, self._width, self._height = cfg, width, height
        super().__init__({
            "i": In(stream.Signature(flow_layout(cfg))),
            "o": Out(stream.Signature(div2_layout(cfg))),
        })

    def elaborate(self, platform):
        m = Module()
        f = shape_of(self._cfg.fx.flow)
        elem = data.StructLayout({"vx": f, "vy": f, "ok_x": 1, "ok_y": 1})
        w, h = self._width, self._height
        m.submodules.vwin = vwin = LineWindow(size=3, elem=elem, width=w, height=h)
        m.submodules.hwin = hwin = RowWindow(size=3, elem=data.ArrayLayout(elem, 3),
                                             width=w, height=h)
        m.d.comb += [
            vwin.i.valid.eq(self.i.valid),
            self.i.ready.eq(vwin.i.ready),
        ]
        for name in ("vx", "vy", "ok_x", "ok_y"):
            m.d.comb += vwin.i.payload.data[name].eq(self.i.payload[name])
        wiring.connect(m, vwin.o, hwin.i)

        nb = hwin.o.payload.win        # nb[column][row], centre nb[1][1]
        ok = nb[2][1].ok_x & nb[0][1].ok_x & nb[1][2].ok_y & nb[1][0].ok_y
        div = (nb[2][1].vx - nb[0][1].vx) + (nb[1][2].vy - nb[1][0].vy)
        en = ~self.o.valid | self.o.ready
        m.d.comb += hwin.o.ready.eq(en)
        with m.If(en):
            m.d.sync += [
                self.o.valid.eq(hwin.o.valid),
                self.o.payload.div2.eq(Mux(ok, div, 0)),
                self.o.payload.ok.eq(ok),
                self.o.payload.sof.eq(hwin.o.payload.sof),
                self.o.payload.eol.eq(hwin.o.payload.eol),
            ]
        return m
