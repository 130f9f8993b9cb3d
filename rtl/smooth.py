"""Smoothing of the divergence: mean of the valid values over an NS x NS window."""

from __future__ import annotations

from amaranth.hdl import EnableInserter, Module, Mux, Signal, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from tauflow.model import fixed
from tauflow.model.config import Config

from .arith import delay, round_shift, saturate
from .layouts import div2_layout, div2_shape, div_s_layout
from .column_sum import ColumnSum
from .row_sum import RowSum

__all__ = ["Smooth"]


class Smooth(wiring.Component):
    """Smoothed divergence, bit for bit :func:`tauflow.model.fixed.smooth`.

    Over the ``n x n`` window (``n = cfg.smooth``, zero and invalid outside the frame):
    ``S`` = sum of the valid ``div2``, ``count`` = number of valid pixels: a box sum,
    separable and running (:class:`~.column_sum.ColumnSum` down the columns over a
    circular buffer of ``n`` lines, :class:`~.row_sum.RowSum` along the rows over a
    delay line), exact.  ``valid = n*n - count <= cfg.max_invalid``; ``div_s =
    saturate(round_shift(S * R[count - first], shifts["div"]), cfg.fx.div)`` with
    ``(first, R) = fixed.recip_table(cfg)`` in a :class:`~amaranth.lib.memory.Memory`
    (read port latency 1), 0 where invalid.  One multiplier, fully pipelined: its
    operands registered (the sum, and the table's read data in a register of its own),
    its product registered twice.

    Cycles per pixel: 1 (plus ``n // 2`` padding lines per frame and ``n // 2`` padding
    columns per line).

    Parameters
    ----------
    cfg : Config
    width, height : int
        Frame size.

    Attributes
    ----------
    i : In(stream.Signature(div2_layout(cfg)))
        ``div2`` (flow codes, ``2 div``) and ``ok``; ``div2`` is ignored where not ``ok``.
    o : Out(stream.Signature(div_s_layout(cfg)))
        ``div_s`` (``cfg.fx.div``, signed Q5.18 per frame, 0 where invalid) and
        ``valid``.  Latency (:meth:`min_latency`): without stalls, the output transfer
        of pixel ``(y, x)`` comes 11 cycles after the input transfer of
        ``(y + n // 2, x + n // 2)`` (zeros are generated past the frame's edge).
    """

    def __init__(self, *, cfg: Config, width: int, height: int):
        self._cfg, self._width, self._height = cfg, width, height
        super().__init__({
            "i": In(stream.Signature(div2_layout(cfg))),
            "o": Out(stream.Signature(div_s_layout(cfg))),
        })

    @staticmethod
    def min_latency(cfg: Config) -> int:
        """Column sum 3, row sum 1; the table index, the table's read, the operands,
        the product and its second register, the rounding, and the output: 7 cycles."""
        return 11

    def elaborate(self, platform):
        m = Module()
        cfg, w, h = self._cfg, self._width, self._height
        n = cfg.smooth
        elem = data.StructLayout({"d": div2_shape(cfg), "ok": 1})
        m.submodules.column_sum = cols = ColumnSum(size=n, elem=elem, width=w, height=h)
        col = ColumnSum.sum_layout(elem, n)
        m.submodules.row_sum = rows = RowSum(size=n, elem=col, width=w, height=h)

        m.d.comb += [
            cols.i.valid.eq(self.i.valid),
            self.i.ready.eq(cols.i.ready),
            cols.i.payload.data.d.eq(Mux(self.i.payload.ok, self.i.payload.div2, 0)),
            cols.i.payload.data.ok.eq(self.i.payload.ok),
        ]
        wiring.connect(m, cols.o, rows.i)

        first, recip = fixed.recip_table(cfg)
        m.submodules.recip = table = Memory(
            shape=unsigned(max(int(recip.max()).bit_length(), 1)), depth=len(recip),
            init=[int(v) for v in recip])
        rd = table.read_port()

        en = Signal()
        m.d.comb += [en.eq(~self.o.valid | self.o.ready), rows.o.ready.eq(en)]
        s_in, count = rows.o.payload.data.d, rows.o.payload.data.ok

        dp = Module()
        # Stage 1: the table index registered (its subtraction and the table's decoding
        # are separate paths); stage 2: the table read; stage 3: the multiplier's
        # operands registered (the table's read data into a register and nothing else);
        # stages 4, 5: its product, registered twice (M and P); stage 6: rounded; stage
        # 7: saturated, the output.
        index = Signal(range(len(recip)), name="index")
        s1 = Signal.like(s_in)
        v1, ok1, sof1, eol1 = Signal(), Signal(), Signal(), Signal()
        dp.d.sync += [index.eq(Mux(count < first, 0, count - first)),
                      s1.eq(s_in), v1.eq(rows.o.valid),
                      ok1.eq(count >= n * n - cfg.max_invalid),
                      sof1.eq(rows.o.payload.sof), eol1.eq(rows.o.payload.eol)]
        m.d.comb += [rd.addr.eq(index), rd.en.eq(en)]
        s2 = delay(dp, s1, 1, name="s2")
        a2, b2 = Signal.like(s1), Signal.like(rd.data)
        dp.d.sync += [a2.eq(s2), b2.eq(rd.data)]
        m3 = Signal((a2 * b2).shape())
        dp.d.sync += m3.eq(a2 * b2)
        p = delay(dp, m3, 1, name="p4")
        # Stage 6: the product rounded into a register; then saturated into the output.
        rounded = round_shift(p, fixed.shifts(cfg)["div"])
        r6 = Signal(rounded.shape(), name="round6")
        dp.d.sync += r6.eq(rounded)
        v2, ok2, sof2, eol2 = (delay(dp, x, 5, name=n + "6") for x, n in
                               ((v1, "v"), (ok1, "ok"), (sof1, "sof"), (eol1, "eol")))
        fmt = cfg.fx.div
        dp.d.sync += [
            self.o.valid.eq(v2),
            self.o.payload.div_s.eq(Mux(ok2, saturate(r6, fmt), 0)),
            self.o.payload.valid.eq(ok2),
            self.o.payload.sof.eq(sof2),
            self.o.payload.eol.eq(eol2),
        ]
        m.submodules.datapath = EnableInserter(en)(dp)
        return m
