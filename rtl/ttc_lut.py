"""TTC code of the smoothed divergence: comparison with the table's boundaries."""

from __future__ import annotations

from amaranth.hdl import Cat, EnableInserter, Module, Mux, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from tauflow.model import fixed
from tauflow.model.config import Config

from .arith import delay, sum_tree
from .layouts import div_s_layout, ttc_layout

__all__ = ["TtcLut"]


class TtcLut(wiring.Component):
    """TTC code per pixel, bit for bit :func:`tauflow.model.fixed.ttc_codes`.

    With ``b = fixed.ttc_boundaries(cfg, cal)`` (decreasing divergence codes; ``cal`` the
    forest's TTC calibration, :class:`~tauflow.model.calibrate.Calibration`, which only
    moves the constants): the code is
    the number of ``b[:-1]`` that ``div_s`` does not exceed (the table index, ``ttc_min +
    code * ttc_step`` seconds), ``NO_COLLISION`` when ``div_s <= b[-1]`` (receding, still,
    or beyond the last entry), ``INVALID`` when not ``valid``.  All comparisons in
    parallel, registered; the count is a registered adder tree over the comparison bits.

    Cycles per pixel: 1.

    Parameters
    ----------
    cfg : Config
    cal : Calibration or None
        TTC calibration (``FixedModel(cfg, forest).cal``); ``None``: the paper's table.

    Attributes
    ----------
    i : In(stream.Signature(div_s_layout(cfg)))
        ``div_s`` (``cfg.fx.div``) and ``valid``.
    o : Out(stream.Signature(ttc_layout(cfg)))
        TTC code (``cfg.fx.ttc_code_bits`` bits).  Latency (:meth:`latency`):
        ``ceil(log2(len(cfg.ttc_table) - 1)) + 2`` cycles from input transfer to output
        transfer (8 at the default table).
    """

    def __init__(self, *, cfg: Config, cal=None):
        if len(cfg.ttc_table) > fixed.NO_COLLISION(cfg):
            raise ValueError("TTC table longer than the code reaches")
        self._cfg, self._cal = cfg, cal
        super().__init__({
            "i": In(stream.Signature(div_s_layout(cfg))),
            "o": Out(stream.Signature(ttc_layout(cfg))),
        })

    @staticmethod
    def latency(cfg: Config) -> int:
        """Cycles from an input transfer to its output transfer (output never stalled)."""
        return max(len(cfg.ttc_table) - 2, 0).bit_length() + 2

    def elaborate(self, platform):
        m = Module()
        dp = Module()
        cfg = self._cfg
        b = [int(v) for v in fixed.ttc_boundaries(cfg, self._cal)]
        en = Signal()
        m.d.comb += [en.eq(~self.o.valid | self.o.ready), self.i.ready.eq(en)]

        d = self.i.payload.div_s
        le = Signal(len(b) - 1)
        far, ok, v1 = Signal(), Signal(), Signal()
        sof1, eol1 = Signal(), Signal()
        dp.d.sync += [
            le.eq(Cat(*(d <= v for v in b[:-1]))),
            far.eq(d <= b[-1]),
            ok.eq(self.i.payload.valid),
            v1.eq(self.i.valid),
            sof1.eq(self.i.payload.sof),
            eol1.eq(self.i.payload.eol),
        ]
        count, levels = sum_tree(dp, [le[k] for k in range(len(le))], name="count")
        far2, ok2 = delay(dp, far, levels, name="far"), delay(dp, ok, levels, name="ok")
        v2 = delay(dp, v1, levels, name="v")
        sof2, eol2 = delay(dp, sof1, levels, name="sof"), delay(dp, eol1, levels, name="eol")
        dp.d.sync += [
            self.o.valid.eq(v2),
            self.o.payload.ttc.eq(Mux(~ok2, fixed.INVALID(cfg),
                                      Mux(far2, fixed.NO_COLLISION(cfg), count))),
            self.o.payload.sof.eq(sof2),
            self.o.payload.eol.eq(eol2),
        ]
        m.submodules.datapath = EnableInserter(en)(dp)
        return m
