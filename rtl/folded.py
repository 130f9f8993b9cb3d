"""Spatial Gabor energies, folded: each filter walks its window one element a cycle.

The parallel stage (:mod:`.spatial_energy`) holds every window in registers and picks
its operands through wide multiplexers; at 44 cycles per pixel that is most of the
core's logic.  Here every window is a memory, read one element per cycle in the order
centre, ``(-1, +1)``, ``(-2, +2)``, ...: the pre-adder pairs each two neighbours as they
arrive, one multiplier per signal (Gauss) or per signal and spatial frequency (Gabor)
takes a product per cycle, and an accumulator per output sums them.  No operand is
multiplexed; the addressing is two counters.  ``ns`` cycles per pixel, the line
buffers at their nominal size (no register copies of the window), and the frame edge
costs nothing: the next frame's first rows are written while the last rows' outputs of
this one are read (:class:`FoldedFilter`).
"""

from __future__ import annotations

import math

from amaranth.hdl import Array, Cat, EnableInserter, Module, Mux, Shape, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from tauflow.model import fixed
from tauflow.model.config import Config
from tauflow.model.fixedpoint import bits_for

from .bram import BankedMemory
from .arith import delay, interval, round_shift, saturate
from . import energy_terms as et
from .layouts import element_layout, energies_shape, energy_layout, shape_of, temporal_layout
from .spatial_energy import SpatialEnergy, _signals, fork_channels, gap_fifo, join_channels

__all__ = ["FoldedFilter", "LanedFilter", "FoldedSpatialEnergy", "spatial_lanes", "combine_groups", "combine_plan",
           "combine_period", "spatial_stage"]

#: Cycles from a window read's address to its element in the pre-adders' register
#: stage: the block RAM and its bank's register (:attr:`~.bram.BankedMemory.LATENCY`),
#: then the register after the banks' multiplexer.
_READ = BankedMemory.LATENCY + 1
#: Read kinds of the window walk: the centre, the element ``k`` back, ``k`` ahead.
_C, _L, _H = 0, 1, 2
#: Operations after the pre-adder: none, centre, pair sum, pair difference.
_NONE, _CENTRE, _SUM, _DIF = 0, 1, 2, 3


def combine_groups(cfg: Config) -> list[tuple[int, int]]:
    """``(f, s)`` of each energy group (:func:`.energy_terms.groups`)."""
    return et.groups(cfg)


#: Cycles of a combiner lane besides its 4 a group: its pipeline (operand load, sums,
#: rounding, the squarer's operand, product and output registers, the energy
#: accumulation) and the output beat, less the overlap with the groups' own cycles.
#: 6 before the squarer's output (P) register.
_COMBINE_FIXED = 7


def combine_plan(cfg: Config, period: int) -> tuple[int, int]:
    """``(lanes, groups per lane)`` of the energy combiners of a Gabor filter that starts
    an output every ``period`` cycles: a lane takes 4 cycles a group and ``4 n + 7`` in
    all (:data:`_COMBINE_FIXED`), which must fit in ``period``."""
    per = max(1, (period - _COMBINE_FIXED) // 4)
    n = len(combine_groups(cfg))
    lanes = math.ceil(n / per)
    return lanes, math.ceil(n / lanes)


def combine_period(cfg: Config, period: int) -> int:
    """The period the combiners allow (at least ``period``)."""
    _, per = combine_plan(cfg, period)
    return max(period, 4 * per + _COMBINE_FIXED)


class FoldedFilter(wiring.Component):
    """A symmetric 1-D filter (Gauss) or a complex Gabor bank with its energies, along
    rows (``axis="x"``) or columns (``axis="y"``) of a ``width`` x ``height`` frame,
    zero outside, over a memory window walked one element a cycle.

    **Window.**  Along ``x`` a memory of ``ns`` elements, along ``y`` of ``ns`` lines
    (``ns * width`` elements), both a :class:`~.bram.BankedMemory` of one write and one
    read port (every block RAM's read data registered, then the banks' selection: an
    element reaches the pre-adders ``_READ`` = 3 cycles after its address), each
    element the ``n_sig`` codes of a pixel.  The input side writes element after element
    (slot ``g mod ns`` for the ``g``-th line or frame row written since reset); the output
    side reads, for output ``a`` (its position along the axis), the elements ``a``,
    ``a - 1``, ``a + 1``, ..., ``a - r``, ``a + r`` (``r = ns // 2``), those outside
    ``0 .. A - 1`` (``A`` the line or frame length) read as zero.  An output starts when
    its last element inside the frame is written (or the input is already in the next
    line / frame); an input is written when no unfinished output needs the element it
    overwrites, at most one frame ahead.  So the ``r`` zero rows (columns) past the end
    of a frame (line) are read while the next one's first ``r`` are written: no
    per-frame fill or drain beyond the latency, and a frame's last outputs leave without
    waiting for the next frame.

    **Arithmetic.**  Each read element goes to a pre-adder per signal that forms the
    centre, the pair sums ``x[a - k] + x[a + k]`` and (Gabor) the pair differences
    ``x[a - k] - x[a + k]``, one a cycle, then a multiplier by the coefficient of that
    step with registered operands, a registered product and the product registered
    again (a DSP48E1's A/B, M and P registers: fully pipelined), and an accumulator.
    Gauss (``kind="gauss"``): coefficient ``g[r + k]``, one multiplier per signal; the
    sums round by ``shifts["spatial_mid"]`` and saturate to ``cfg.fx.spatial_mid``, one
    output beat of ``n_sig`` codes.  Gabor
    (``kind="gabor"``): per signal and spatial frequency one multiplier and two
    accumulators (pair sums by the real taps, differences by the imaginary ones); then
    :func:`combine_plan` lanes form the energies of each ``(fT, fS)`` group (the four
    products' sums and differences, rounding by ``shifts["spatial"]``, saturation to
    ``cfg.fx.spatial``, squares: one squarer a lane, operands, product and output
    registered), exactly
    :func:`tauflow.model.fixed.spatial_energy`.

    **Lanes and grids.**  ``step`` and ``phase``: the outputs are the positions ``phase,
    phase + step, ...`` along the axis: of each line along ``x`` (:class:`LanedFilter`'s
    lanes, a probe grid's columns), of each frame along ``y`` (a probe grid's rows; the
    other rows are written and read as window elements only); ``depth``: window slots
    along the axis (at least ``ns``; more let the input run ahead of the output being
    computed).  ``nsig``: codes per element (default ``2 len(ft_pos) - 1``, the real
    temporal signals); ``word``: the Gauss output, ``"spatial_mid"`` or ``"gauss_dog"``
    (:attr:`~tauflow.model.config.Formats.gauss_first`), its format and shift.

    Cycles per output: ``period`` (at least ``ns``; Gabor: at least
    :func:`combine_period`).  The whole datapath holds while the output beat waits.

    Attributes
    ----------
    i : In(stream.Signature(element_layout(ArrayLayout(code, n_sig))))
        Elements in raster order; framing is regenerated, the input's is not used.
    o : Out(stream.Signature(element_layout(...)))
        Gauss: ``n_sig`` codes of ``word``; Gabor:
        :func:`~.layouts.energies_shape`.  Output ``(y, x)`` in raster order.
    """

    def __init__(self, *, cfg: Config, axis: str, kind: str, code, width: int,
                 height: int, period: int = 0, step: int = 1, phase: int = 0,
                 depth: int = 0, share: bool = False, nsig: int = 0,
                 word: str = "spatial_mid"):
        if axis not in ("x", "y") or kind not in ("gauss", "gabor"):
            raise ValueError(f"axis must be x or y and kind gauss or gabor, got {axis}, {kind}")
        length = width if axis == "x" else height
        if step < 1 or not 0 <= phase < step or phase >= length:
            raise ValueError(f"step {step} / phase {phase}: outputs every step-th position "
                             "along the axis, 0 <= phase < min(step, its length)")
        if word not in ("spatial_mid", "gauss_dog"):
            raise ValueError(f"the Gauss output word is spatial_mid or gauss_dog, not {word!r}")
        self._step, self._phase, self._word = step, phase, word
        self._depth = max(depth, cfg.ns)
        if share and kind != "gauss":
            raise ValueError("only the Gauss filter shares its multipliers")
        self._share = share
        if cfg.ns < 3:
            raise ValueError(f"ns must be at least 3, got {cfg.ns}")
        self._cfg, self._axis, self._kind = cfg, axis, kind
        self._code = Shape.cast(code)
        self._w, self._h = width, height
        self._nsig = nsig or _signals(cfg)[1]
        period = max(period, cfg.ns + 1 if share else cfg.ns)
        if kind == "gabor":
            period = combine_period(cfg, period)
        self._period = period
        fx = cfg.fx
        out = (data.ArrayLayout(shape_of(getattr(fx, word)), self._nsig) if kind == "gauss"
               else energies_shape(cfg))
        super().__init__({
            "i": In(stream.Signature(element_layout(data.ArrayLayout(self._code,
                                                                     self._nsig)))),
            "o": Out(stream.Signature(element_layout(out))),
        })

    @property
    def period(self) -> int:
        """Cycles per output."""
        return self._period

    def _coefs(self):
        """Per bank (Gauss: one; Gabor: one per fS) ``(centre/sum taps, difference taps)``
        indexed by ``k = 0 .. r``."""
        tp, r = fixed.taps(self._cfg), self._cfg.ns // 2
        if self._kind == "gauss":
            return [([int(v) for v in tp.gauss[r:]], [0] * (r + 1))]
        return [([int(v) for v in tp.gabor_re[s, r:]], [int(v) for v in tp.gabor_im[s, r:]])
                for s in range(len(self._cfg.fs))]

    def elaborate(self, platform):
        m = Module()
        dp = Module()
        cfg, fx = self._cfg, self._cfg.fx
        ns, r = cfg.ns, cfg.ns // 2
        w, h = self._w, self._h
        along_x = self._axis == "x"
        A, B = (w, 1) if along_x else (h, w)
        D = self._depth             # window slots along the axis
        N = D * B
        nsig, code = self._nsig, self._code
        period = self._period

        en = Signal()
        m.d.comb += en.eq(~self.o.valid | self.o.ready)

        elem = data.ArrayLayout(code, nsig)
        m.submodules.mem = mem = BankedMemory(width=elem.size, depth=N)
        rd_data = data.View(elem, mem.r_data)

        def inc(v):
            return Mux(v >= N - B, v + B - N, v + B) if N > B else v

        def dec(v):
            return Mux(v < B, v + N - B, v - B) if N > B else v

        def add(v, d):
            """``v + d`` mod ``N`` for a constant ``d``."""
            d %= N
            return Mux(v >= N - d, v + d - N, v + d) if d else v

        # --- input side: position (ia, ib), slot base ibase = slot * B ------------------
        ia, ib = Signal(range(A), name="ia"), Signal(range(max(B, 2)), name="ib")
        ibase = Signal(range(N), name="ibase")
        ahead = Signal(2, name="ahead")   # frames (lines) the input is ahead of the next output
        # --- output side: the next output (oa, ob), slot base obase; the one being read --
        step, phase = self._step, self._phase
        oa = Signal(range(A), name="oa", init=phase)
        ob = Signal(range(max(B, 2)), name="ob")
        o_end_a = Signal(name="o_end_a")    # oa is the last output position of its line
        m.d.comb += o_end_a.eq(oa >= A - step)
        obase = Signal(range(N), name="obase", init=phase * B % N)
        oy = Signal(range(h), name="oy")
        ca, cb = Signal(range(A), name="ca"), Signal(range(max(B, 2)), name="cb")
        cbase = Signal(range(N), name="cbase")
        c_sof, c_eol = Signal(name="c_sof"), Signal(name="c_eol")

        active = Signal(name="active")
        j = Signal(range(period), name="j")
        k = Signal(range(r + 1), name="k")
        # The control's decisions come from registers (each kept equal to the expression
        # in its comment, updated with the state it follows): no adder or multiplexer
        # between the walk's counters and the input's ready.
        reading = Signal(name="reading")            # active & (j < ns)
        turn = Signal(name="turn", init=1)          # ~active | (j == period - 1)
        o_first = Signal(name="o_first", init=1)    # (oa == phase) & (ob == 0)
        need_a = Signal(range(A), name="need_a",    # min(oa + r, A - 1)
                        init=min(phase + r, A - 1))
        o_d = Signal(range(A + D), name="o_d", init=phase + D - r)    # oa + D - r
        c_d = Signal(range(A + D), name="c_d")                        # ca + D - r
        ia_a = Signal(range(2 * A), name="ia_a", init=A)              # ia + A

        # Output `(oa, ob)` may start: its last element inside the frame is written.
        written = Signal(name="written")
        m.d.comb += written.eq((ahead != 0) | (ia > need_a) | ((ia == need_a) & (ib > ob)))
        # Input `(ia, ib)` may be written: every output up to (ia + ahead_u A - r - 1, ib)
        # is done, counting from the first unfinished one (u: the one being read, if any,
        # else the next): u + D - r > ia + (ahead_u != 0) A, or equal and ub > ib.  The
        # four cases (reading or not, ahead_u zero or not) compare in parallel.
        wrap = Signal(name="wrap")
        m.d.comb += wrap.eq(reading & o_first)
        ahead_u = Signal(2, name="ahead_u")
        m.d.comb += ahead_u.eq(ahead + wrap)
        fits = {}
        for rd, (u_d, ub) in ((0, (o_d, ob)), (1, (c_d, cb))):
            later = ub > ib
            for x, lim in ((0, ia), (1, ia_a)):
                fits[rd, x] = Signal(name=f"fits{rd}{x}")
                m.d.comb += fits[rd, x].eq((u_d > lim) | ((u_d == lim) & later))
        free = Signal(name="free")
        m.d.comb += free.eq((ahead_u <= 1) & Mux(reading, Mux(ahead_u != 0, fits[1, 1],
                                                                fits[1, 0]),
                                                  Mux(ahead_u != 0, fits[0, 1], fits[0, 0])))

        take = Signal(name="take")
        m.d.comb += [take.eq(self.i.valid & free), self.i.ready.eq(en & free)]
        m.d.comb += [mem.w_addr.eq(ibase + ib), mem.w_data.eq(self.i.payload.data),
                     mem.w_en.eq(en & take)]
        i_end = Signal(name="i_end")
        m.d.comb += i_end.eq(take & (ia == A - 1) & (ib == B - 1))
        with dp.If(take):
            with dp.If(ib == B - 1):
                dp.d.sync += [ib.eq(0), ibase.eq(inc(ibase)),
                              ia.eq(Mux(ia == A - 1, 0, ia + 1)),
                              ia_a.eq(Mux(ia == A - 1, A, ia_a + 1))]
            with dp.Else():
                dp.d.sync += ib.eq(ib + 1)

        # --- the walk of one output: j = 0 .. period - 1, reads while j < ns ------------
        lo_base, hi_base = Signal(range(N), name="lo_base"), Signal(range(N), name="hi_base")
        lo_lim, hi_lim = Signal(range(A), name="lo_lim"), Signal(range(A), name="hi_lim")
        start = Signal(name="start")
        m.d.comb += start.eq(written & turn)
        o_wrap = Signal(name="o_wrap")
        m.d.comb += o_wrap.eq(start & o_end_a & (ob == B - 1))
        with dp.If(start):
            dp.d.sync += [active.eq(1), j.eq(0), k.eq(0), ca.eq(oa), cb.eq(ob),
                          reading.eq(1), turn.eq(0), c_d.eq(o_d), o_first.eq(0),
                          cbase.eq(obase), lo_lim.eq(oa), hi_lim.eq(A - 1 - oa),
                          lo_base.eq(dec(obase)), hi_base.eq(inc(obase)),
                          c_eol.eq(ob == B - 1 if not along_x else o_end_a),
                          c_sof.eq(((oy == 0) if along_x else (ob == 0)) & (oa == phase))]
            with dp.If(ob == B - 1):
                if step == 1:
                    dp.d.sync += obase.eq(inc(obase))
                else:       # the next output's slot: step on, or wrap to the next frame
                    last = phase + step * ((A - 1 - phase) // step)
                    dp.d.sync += obase.eq(Mux(o_end_a, add(obase, (A - last + phase) * B),
                                              add(obase, step * B)))
                dp.d.sync += [ob.eq(0), oa.eq(Mux(o_end_a, phase, oa + step)),
                              o_first.eq(o_end_a),   # (oa never below phase)
                              o_d.eq(Mux(o_end_a, phase + D - r, o_d + step)),
                              need_a.eq(Mux(o_end_a, min(phase + r, A - 1),
                                            Mux(oa + step + r > A - 1, A - 1,
                                                oa + step + r)))]
                if along_x:
                    with dp.If(o_end_a):
                        dp.d.sync += oy.eq(Mux(oy == h - 1, 0, oy + 1))
            with dp.Else():
                dp.d.sync += ob.eq(ob + 1)
        with dp.Elif(active):
            # (period >= ns: j < ns - 1 is never the walk's last cycle)
            dp.d.sync += [reading.eq(j < ns - 1), turn.eq(j >= period - 2)]
            with dp.If(j == period - 1):
                dp.d.sync += active.eq(0)
            with dp.Else():
                dp.d.sync += j.eq(j + 1)
            with dp.If(reading & (j != 0)):
                with dp.If(j[0]):
                    dp.d.sync += [k.eq(k + 1), lo_base.eq(dec(lo_base))]
                with dp.Else():
                    dp.d.sync += hi_base.eq(inc(hi_base))
        with dp.If(i_end & ~o_wrap):
            dp.d.sync += ahead.eq(ahead + 1)
        with dp.Elif(o_wrap & ~i_end):
            dp.d.sync += ahead.eq(ahead - 1)

        kind = Signal(2, name="kind")
        inside = Signal(name="inside")
        base = Signal(range(N), name="rbase")
        m.d.comb += [
            kind.eq(Mux(j == 0, _C, Mux(j[0], _L, _H))),
            base.eq(Mux(j == 0, cbase, Mux(j[0], lo_base, hi_base))),
            # lo: the pair k + 1 (k counts the pairs begun); hi: the pair k
            inside.eq(Mux(j == 0, 1, Mux(j[0], k < lo_lim, k <= hi_lim))),
            mem.r_addr.eq(base + cb),
            mem.en.eq(en),
        ]
        # Framing of the output, kept with its last read.
        o_last = Signal(name="o_last")
        m.d.comb += o_last.eq(reading & (j == ns - 1))
        meta = [Signal(name="sof_h"), Signal(name="eol_h")]
        with dp.If(o_last):
            dp.d.sync += [meta[0].eq(c_sof), meta[1].eq(c_eol)]

        # --- S1: the element arrives (each block RAM's read data registered, the banks'
        # registers selected and registered once more: no logic between a block RAM's
        # output and its register); pre-adders ------------------------------------------
        v1 = delay(dp, reading, _READ, name="v1")
        kind1 = delay(dp, kind, _READ, name="kind1")
        k1 = delay(dp, k + Mux(kind == _L, 1, 0), _READ, name="k1")   # the pair of the read
        in1 = delay(dp, inside, _READ, name="in1")

        x = [Signal(code, name=f"x{q}") for q in range(nsig)]
        for q in range(nsig):
            m.d.comb += x[q].eq(Mux(in1, delay(dp, rd_data[q], 1, name=f"rq{q}"), 0))
        opnd = signed(code.width + 1)
        op2 = Signal(2, name="op2")
        k2 = Signal(range(r + 1), name="k2")
        pend = Signal(name="pend_dif")
        arr_l, arr_h = v1 & (kind1 == _L), v1 & (kind1 == _H)
        share = self._share
        # The centre's product: with the L1 arrival (Gabor: the pair difference slots are
        # taken), or, shared Gauss, with its own arrival (every product on every other
        # cycle, the free ones for the partner signal).
        cen = v1 & (kind1 == _C) if share else arr_l & (k1 == 1)
        dp.d.sync += [op2.eq(Mux(cen, _CENTRE,
                                 Mux(arr_h, _SUM, Mux(pend, _DIF, _NONE)))),
                      k2.eq(Mux(cen, 0, Mux(arr_h, k1, k2))),
                      pend.eq(arr_h)]
        opnd2 = []
        for q in range(nsig):
            c_reg = Signal(code, name=f"c{q}")
            lo = Signal(code, name=f"lo{q}")
            hi = Signal(code, name=f"hi{q}")
            o2 = Signal(opnd, name=f"ad{q}")
            with dp.If(v1 & (kind1 == _C)):
                dp.d.sync += c_reg.eq(x[q])
            with dp.If(arr_l):
                dp.d.sync += lo.eq(x[q])
            with dp.If(arr_h):
                dp.d.sync += hi.eq(x[q])
            dp.d.sync += o2.eq(Mux(cen, x[q] if share else c_reg,
                                   Mux(arr_h, lo + x[q], lo - hi)))
            opnd2.append(o2)

        # Coefficients of the operation (one register per bank, shared by the signals).
        banks = self._coefs()
        coef_w = bits_for(min(min(min(a), min(b)) for a, b in banks) - 1,
                          max(max(max(a), max(b)) for a, b in banks) + 1)
        coef2 = []
        for bi, (cs, cd) in enumerate(banks):
            c2 = Signal(signed(coef_w), name=f"coef{bi}")
            k_next = Mux(cen, 0, Mux(arr_h, k1, k2))
            sel_d = ~cen & ~arr_h
            with dp.Switch(k_next):
                for kk in range(r + 1):
                    with dp.Case(kk):
                        dp.d.sync += c2.eq(Mux(sel_d, cd[kk], cs[kk]))
            coef2.append(c2)

        # Accumulator width: every sum over a window of full-scale elements.
        c_lo, c_hi = interval(code)
        mx = max(-c_lo, c_hi)
        bound = max(mx * (abs(cs[0]) + 2 * sum(abs(v) for v in cs[1:]) +
                          2 * sum(abs(v) for v in cd[1:])) for cs, cd in banks)
        acc_shape = signed(bits_for(-bound, bound))

        # --- S2: products (MREG); S3: products registered again (PREG); S4: accumulate;
        # S5: done.  The second product register is the DSP48E1's P register: with it
        # every multiplier is fully pipelined (inputs, M and P), and the accumulators
        # (two per Gabor product, reloaded at each window's centre) stay in fabric.
        op4 = delay(dp, op2, 2, name="op4")
        k4 = delay(dp, k2, 2, name="k4")
        last_op = _SUM if self._kind == "gauss" else _DIF
        meta4 = meta
        accs = {}
        if share:
            # Signal 2p + 1 one cycle behind signal 2p, on their shared multiplier.  The
            # multiplexed operands are registered (the DSP48E1's A/B registers), so this
            # path is a cycle longer than the others: S3 operands, S4 M, S5 P, S6 sums.
            op2d = delay(dp, op2, 1, name="op2d")
            op5 = delay(dp, op2, 3, name="op5")
            op5d = delay(dp, op2d, 3, name="op5d")
            k5d = delay(dp, k2, 4, name="k5d")
            coefd = delay(dp, coef2[0], 1, name="coef2d")
            act2 = (op2 == _CENTRE) | (op2 == _SUM)
            done5 = delay(dp, (op5d == _SUM) & (k5d == r), 1, name="done6")
            for q in range(0, nsig, 2):
                pair = q + 1 < nsig
                a3 = Signal(opnd, name=f"a{q}_0")
                b3 = Signal(signed(coef_w), name=f"b{q}_0")
                if pair:
                    o2d = delay(dp, opnd2[q + 1], 1, name=f"ad{q + 1}d")
                    dp.d.sync += [a3.eq(Mux(act2, opnd2[q], o2d)),
                                  b3.eq(Mux(act2, coef2[0], coefd))]
                else:
                    dp.d.sync += [a3.eq(opnd2[q]), b3.eq(coef2[0])]
                p3 = Signal(acc_shape, name=f"p{q}_0")
                dp.d.sync += p3.eq(a3 * b3)
                p4 = delay(dp, p3, 1, name=f"pp{q}_0")
                for qq, o in ((q, op5), (q + 1, op5d))[:2 if pair else 1]:
                    a_s = Signal(acc_shape, name=f"acc{qq}_0")
                    with dp.If((o == _CENTRE) | (o == _SUM)):
                        dp.d.sync += a_s.eq(Mux(o == _CENTRE, 0, a_s) + p4)
                    accs[qq, 0] = (a_s, None)
        else:
            done5 = delay(dp, (op4 == last_op) & (k4 == r), 1, name="done5")
        for q in range(nsig) if not share else ():
            for bi in range(len(banks)):
                p3 = Signal(acc_shape, name=f"p{q}_{bi}")
                dp.d.sync += p3.eq(opnd2[q] * coef2[bi])
                p4 = delay(dp, p3, 1, name=f"pp{q}_{bi}")
                a_s = Signal(acc_shape, name=f"acc{q}_{bi}")
                with dp.If((op4 == _CENTRE) | (op4 == _SUM)):
                    dp.d.sync += a_s.eq(Mux(op4 == _CENTRE, 0, a_s) + p4)
                a_d = None
                if self._kind == "gabor":
                    a_d = Signal(acc_shape, name=f"dacc{q}_{bi}")
                    with dp.If(op4 == _DIF):
                        dp.d.sync += a_d.eq(Mux(k4 == 1, 0, a_d) + p4)
                accs[q, bi] = (a_s, a_d)

        if self._kind == "gauss":
            sh = fixed.shifts(cfg)[self._word]
            dp.d.sync += self.o.valid.eq(done5)
            with dp.If(done5):
                dp.d.sync += [self.o.payload.sof.eq(meta4[0]), self.o.payload.eol.eq(meta4[1])]
                for q in range(nsig):
                    dp.d.sync += self.o.payload.data[q].eq(
                        saturate(round_shift(accs[q, 0][0], sh), getattr(fx, self._word)))
        else:
            self._energies(m, dp, accs, done5, meta4, acc_shape)

        m.submodules.datapath = EnableInserter(en)(dp)
        return m

    def _energies(self, m, dp, accs, done, meta, acc_shape):
        """Holds of the accumulators, then the combiner lanes and their squarers."""
        cfg, fx = self._cfg, self._cfg.fx
        sh = fixed.shifts(cfg)["spatial"]
        lanes, per = combine_plan(cfg, self._period)
        groups = combine_groups(cfg)
        t_end = 4 * per + _COMBINE_FIXED - 2

        hold = {}
        for (q, bi), (a_s, a_d) in accs.items():
            hs = Signal(acc_shape, name=f"hs{q}_{bi}")
            hd = Signal(acc_shape, name=f"hd{q}_{bi}")
            with dp.If(done):
                dp.d.sync += [hs.eq(a_s), hd.eq(a_d)]
            hold[q, bi] = (hs, hd)
        sof_h, eol_h = Signal(name="sof_e"), Signal(name="eol_e")
        with dp.If(done):
            dp.d.sync += [sof_h.eq(meta[0]), eol_h.eq(meta[1])]

        t = Signal(range(t_end + 1), name="ct")
        run = Signal(name="crun")
        with dp.If(done):
            dp.d.sync += [run.eq(1), t.eq(0)]
        with dp.Elif(run):
            dp.d.sync += t.eq(t + 1)
            with dp.If(t == t_end):
                dp.d.sync += run.eq(0)
        dp.d.sync += self.o.valid.eq(run & (t == t_end))
        with dp.If(run & (t == t_end)):
            dp.d.sync += [self.o.payload.sof.eq(sof_h), self.o.payload.eol.eq(eol_h)]

        pair = signed(acc_shape.width + 1)
        sp = shape_of(fx.spatial)
        energies = self.o.payload.data
        for li in range(lanes):
            mine = groups[li * per:(li + 1) * per]
            ops = [Signal(acc_shape, name=f"l{li}_{n}") for n in et.PARTS]
            g_a = Signal(range(per + 1), name=f"l{li}_g")
            m.d.comb += g_a.eq(t >> 2)
            with dp.If(run & (t[:2] == 0)):
                with dp.Switch(g_a):
                    for g, (f, s) in enumerate(mine):
                        # (the sum accumulator holds the real taps' products, the
                        # difference one the imaginary taps')
                        srcs = [0 if (q := et.part_signal(cfg, f, p)) is None else
                                hold[q, s][et.part_filter(p) == "im"]
                                for p in range(len(et.PARTS))]
                        with dp.Case(g):
                            dp.d.sync += [o.eq(v) for o, v in zip(ops, srcs)]
            # Every group's values as an f >= 1 group's (fT = 0: P_ir = P_ii = 0, and
            # its -fT output is not kept), in order: +fT re, im, then -fT re, im.
            terms = [t for _, re, im in et.group_values(1) for t in (re, im)]
            vs = [Signal(pair, name=f"l{li}_v{n}") for n in range(len(terms))]
            dp.d.sync += [v.eq(et.combine(term, ops)) for v, term in zip(vs, terms)]
            rs = [Signal(sp, name=f"l{li}_r{n}") for n in range(len(vs))]
            with dp.If(run & (t[:2] == 2)):
                dp.d.sync += [rv.eq(saturate(round_shift(v, sh), fx.spatial))
                              for rv, v in zip(rs, vs)]
            # Squarer: u = t - 3 counts the squares (one a cycle), four a group.
            u = Signal(range(t_end + 1), name=f"l{li}_u")
            m.d.comb += u.eq(t - 3)
            sqv = Signal(name=f"l{li}_sqv")
            opnd = Signal(sp, name=f"l{li}_sqop")
            usq = Signal(range(t_end + 1), name=f"l{li}_usq")
            dp.d.sync += [sqv.eq(run & (t >= 3) & (u < 4 * len(mine))), usq.eq(u)]
            with dp.Switch(u[:2]):
                for n in range(len(rs)):
                    with dp.Case(n):
                        dp.d.sync += opnd.eq(rs[n])
            sq = Signal(unsigned(2 * sp.width), name=f"l{li}_sq")
            sq_v = Signal(name=f"l{li}_sq_v")
            usq2 = Signal(range(t_end + 1), name=f"l{li}_usq2")
            dp.d.sync += [sq.eq(opnd * opnd), sq_v.eq(sqv), usq2.eq(usq)]
            # The square registered again (the DSP48E1's P register), like the filters'.
            sq, sq_v, usq2 = (delay(dp, sq, 1, name=f"l{li}_sqp"),
                              delay(dp, sq_v, 1, name=f"l{li}_sqp_v"),
                              delay(dp, usq2, 1, name=f"l{li}_usq3"))
            e_acc = Signal(unsigned(2 * sp.width), name=f"l{li}_eacc")
            with dp.If(sq_v & ~usq2[0]):
                dp.d.sync += e_acc.eq(sq)
            with dp.If(sq_v & usq2[0]):
                with dp.Switch(usq2 >> 1):
                    for g, (f, s) in enumerate(mine):
                        with dp.Case(2 * g):
                            dp.d.sync += energies[et.feature_index(cfg, f, s, +1)].eq(
                                e_acc + sq)
                        if f:
                            with dp.Case(2 * g + 1):
                                dp.d.sync += energies[et.feature_index(cfg, f, s, -1)].eq(
                                    e_acc + sq)


class LanedFilter(wiring.Component):
    """``lanes`` :class:`FoldedFilter` side by side, lane ``j`` computing the outputs at
    the columns ``x = j (mod lanes)``: one output every ``period / lanes`` cycles.

    Along ``y`` an output at column ``x`` reads only column ``x``, so lane ``j`` is a
    filter of a ``width / lanes`` wide frame and takes only its columns (input element
    ``x`` goes to lane ``x mod lanes``): the line memories are split, not copied.  Along
    ``x`` every lane sees every element (a fork: an element moves on when every lane has
    it) and walks its own ``ns``-element window for the outputs ``j, j + lanes, ...``
    (``step=lanes``, ``phase=j``).  The outputs leave in raster order, lanes ``0 ..
    lanes - 1`` in turn, framing regenerated.  No lane waits for another except through
    this order, and every lane has the elements its next output needs no later than the
    lane whose output is due (they are written in raster order), so the lanes cannot
    deadlock.  ``width`` must be a multiple of ``lanes``, and along ``x`` a lane's outputs
    closer than ``ns - 1`` (``lanes * grid < ns - 1``: with windows that no longer
    overlap the window bookkeeping stalls or repeats an output under some stall
    patterns, found by random stalls).

    ``grid`` s: the outputs are every s-th position along the axis only (a probe grid,
    ``Config.stride``): along ``x`` lane ``j`` computes the grid columns ``j (mod
    lanes)`` (the positions ``s j, s (j + lanes), ...``; ``width`` a multiple of ``s
    lanes``, and at least ``2 s lanes``: with one output a lane a line the lanes'
    window bookkeeping stalls), along ``y`` every lane the rows ``0, s, 2 s, ...`` of its columns, with
    ``ns + s`` lines of window (so that the ``s - 1`` rows between two grid rows are
    written while the earlier grid row is computed).
    ``nsig``, ``word``: as :class:`FoldedFilter`'s.

    The interface is :class:`FoldedFilter`'s.
    """

    def __init__(self, *, cfg: Config, axis: str, kind: str, code, width: int, height: int,
                 period: int, lanes: int, share: bool = False, grid: int = 1, nsig: int = 0,
                 word: str = "spatial_mid"):
        self.check(cfg, axis=axis, width=width, height=height, lanes=lanes, grid=grid)
        along_x = axis == "x"
        self._axis, self._width, self._height = axis, width, height
        #: output frame: every ``grid``-th position along the axis
        self._ow, self._oh = (width // grid, height) if along_x else (width, -(-height // grid))
        self._lanes = [
            FoldedFilter(cfg=cfg, axis=axis, kind=kind, code=code,
                         width=width if along_x else width // lanes, height=height,
                         period=period, step=lanes * grid if along_x else grid,
                         phase=j * grid if along_x else 0,
                         depth=(self.x_depth(cfg, lanes, grid) if along_x
                                else cfg.ns + grid if grid > 1 else 0),
                         share=share, nsig=nsig, word=word)
            for j in range(lanes)]
        sig = self._lanes[0].signature
        super().__init__({"i": sig.members["i"], "o": sig.members["o"]})

    @staticmethod
    def check(cfg: Config, *, axis: str, width: int, height: int, lanes: int,
              grid: int = 1) -> None:
        """Raise ``ValueError`` unless the lanes fit (the rules of the constructor).  A
        stage that builds lanes in its constructor calls this first, so that no lane is
        left half-built (and unelaborated) by a rule failing."""
        along_x = axis == "x"
        if lanes < 1 or grid < 1 or width % (lanes * grid if along_x else lanes):
            raise ValueError(f"lanes (times the grid step along x) must divide the width: "
                             f"{width} x {height}, {lanes} lanes, grid {grid}")
        if along_x and grid > 1 and width < 2 * lanes * grid:
            raise ValueError(f"along x on a grid, at least two outputs a lane a line: width "
                             f"{width} < 2 x {lanes} lanes x grid {grid}")
        if along_x and lanes * grid > 1 and lanes * grid >= cfg.ns - 1:
            raise ValueError(f"along x a lane's outputs must be closer than ns - 1 = "
                             f"{cfg.ns - 1}: {lanes} lanes x grid {grid}")

    @property
    def period(self) -> int:
        """Cycles per output of each lane."""
        return self._lanes[0].period

    @staticmethod
    def x_depth(cfg: Config, lanes: int, grid: int = 1) -> int:
        """Window slots of an ``x`` lane: the ``ns + grid (lanes - 1)`` elements that the
        lanes' current outputs read together, and ``grid lanes`` more so that the input
        runs on while they are computed."""
        return cfg.ns + grid * (2 * lanes - 1) if lanes * grid > 1 else cfg.ns

    def elaborate(self, platform):
        m = Module()
        lanes, n = self._lanes, len(self._lanes)
        if n == 1:      # the filter itself (its own framing is the output's)
            m.submodules.lane0 = f = lanes[0]
            wiring.connect(m, wiring.flipped(self.i), f.i)
            wiring.connect(m, f.o, wiring.flipped(self.o))
            return m
        for j, f in enumerate(lanes):
            m.submodules[f"lane{j}"] = f
            m.d.comb += f.i.payload.eq(self.i.payload)
        if self._axis == "y":
            cur = Signal(range(n), name="in_lane")
            m.d.comb += self.i.ready.eq(Array(f.i.ready for f in lanes)[cur])
            for j, f in enumerate(lanes):
                m.d.comb += f.i.valid.eq(self.i.valid & (cur == j))
            with m.If(self.i.valid & self.i.ready):
                m.d.sync += cur.eq(Mux(cur == n - 1, 0, cur + 1))
        else:
            done = Signal(n, name="taken")
            ok = Cat(f.i.ready | done[j] for j, f in enumerate(lanes))
            m.d.comb += self.i.ready.eq(ok.all())
            for j, f in enumerate(lanes):
                m.d.comb += f.i.valid.eq(self.i.valid & ~done[j])
            with m.If(self.i.valid & self.i.ready):
                m.d.sync += done.eq(0)
            with m.Else():
                for j, f in enumerate(lanes):
                    with m.If(f.i.valid & f.i.ready):
                        m.d.sync += done[j].eq(1)
        sel = Signal(range(n), name="out_lane")
        ow, oh = self._ow, self._oh
        x, y = Signal(range(ow), name="ox"), Signal(range(oh), name="oy")
        m.d.comb += [self.o.valid.eq(Array(f.o.valid for f in lanes)[sel]),
                     self.o.payload.data.eq(Array(f.o.payload.data for f in lanes)[sel]),
                     self.o.payload.sof.eq((x == 0) & (y == 0)),
                     self.o.payload.eol.eq(x == ow - 1)]
        for j, f in enumerate(lanes):
            m.d.comb += f.o.ready.eq(self.o.ready & (sel == j))
        with m.If(self.o.valid & self.o.ready):
            m.d.sync += sel.eq(Mux(sel == n - 1, 0, sel + 1))
            with m.If(x == ow - 1):
                m.d.sync += [x.eq(0), y.eq(Mux(y == oh - 1, 0, y + 1))]
            with m.Else():
                m.d.sync += x.eq(x + 1)
        return m


class FoldedSpatialEnergy(wiring.Component):
    """Spatial Gabor energies of both channels, bit for bit
    :func:`tauflow.model.fixed.spatial_energy`, from four :class:`FoldedFilter` (or,
    below ``ns`` cycles per pixel, four :class:`LanedFilter` of :func:`spatial_lanes`
    lanes each):

    * horizontal: Gauss along ``y`` (line memory of temporal codes), a FIFO, Gabor along
      ``x`` (a memory of ``ns`` Gauss outputs);
    * vertical: a FIFO, Gauss along ``x``, Gabor along ``y`` (line memory of Gauss
      outputs);

    a fork in front (the beat moves when both channels have it) and a join behind.
    Cycles per pixel (:meth:`cycles_per_pixel`): one filter's period (``ns`` at least; the
    Gabor combiners may ask a few more at small ``ns``) divided by the lanes; no
    per-frame fill or drain.  In lanes every filter's period is ``ns + 1`` at least:
    the Gauss filters then take two signals on each multiplier, one cycle apart
    (``share``).  Multipliers per lane and channel: ``n_sig`` (Gauss; in lanes
    ``ceil(n_sig / 2)``) + ``n_sig * len(fs)`` (Gabor) + the combiners' squarers, ``n_sig
    = 2 len(ft_pos) - 1``.  Memory: ``ns * width`` elements of each line memory (split
    between the lanes), ``ns`` of each row memory (:meth:`LanedFilter.x_depth` per lane).

    The interface is :class:`~.spatial_energy.SpatialEnergy`'s.
    """

    def __init__(self, *, cfg: Config, width: int, height: int, cycles: int = 0):
        self._cfg, self._width, self._height = cfg, width, height
        self._lanes = spatial_lanes(cfg, cycles)
        if width % self._lanes:
            raise ValueError(f"{self._lanes} spatial lanes must divide the width {width}")
        self._period = self.period_of(cfg=cfg, cycles=cycles)
        self._cycles_asked = cycles
        self._cycles = self.cycles_per_pixel(cfg=cfg, cycles=cycles)
        super().__init__({
            "i": In(stream.Signature(temporal_layout(cfg))),
            "o": Out(stream.Signature(energy_layout(cfg))),
        })

    @staticmethod
    def period_of(*, cfg: Config, cycles: int = 0) -> int:
        """Cycles per output of each filter lane."""
        lanes = spatial_lanes(cfg, cycles)
        return combine_period(cfg, max(cycles, cfg.ns)) if lanes == 1 else _laned_period(cfg)

    @staticmethod
    def cycles_per_pixel(*, cfg: Config, cycles: int = 0):
        """The period over the lanes (an int, or a float where they do not divide)."""
        lanes = spatial_lanes(cfg, cycles)
        period = FoldedSpatialEnergy.period_of(cfg=cfg, cycles=cycles)
        return period // lanes if period % lanes == 0 else period / lanes

    @staticmethod
    def multipliers_of(*, cfg: Config, cycles: int = 0) -> int:
        nsig = _signals(cfg)[1]
        period = FoldedSpatialEnergy.period_of(cfg=cfg, cycles=cycles)
        lanes = spatial_lanes(cfg, cycles)
        gauss = nsig if lanes == 1 else (nsig + 1) // 2
        return 2 * lanes * (gauss + nsig * len(cfg.fs) + combine_plan(cfg, period)[0])

    @staticmethod
    def memory_bits(*, cfg: Config, width: int, cycles: int = 0) -> int:
        nsig = _signals(cfg)[1]
        per = nsig * (cfg.fx.temporal.width + cfg.fx.spatial_mid.width)
        lanes = spatial_lanes(cfg, cycles)
        return (cfg.ns * width + lanes * LanedFilter.x_depth(cfg, lanes)) * per

    @property
    def cycles(self):
        return self._cycles

    @property
    def multipliers(self) -> int:
        return self.multipliers_of(cfg=self._cfg, cycles=self._cycles_asked)

    def elaborate(self, platform):
        m = Module()
        cfg, fx = self._cfg, self._cfg.fx
        w, h, period, lanes = self._width, self._height, self._period, self._lanes
        F = len(cfg.ft_pos)
        nsig = _signals(cfg)[1]
        t_code, m_code = shape_of(fx.temporal), shape_of(fx.spatial_mid)

        def filt(axis, kind, code):
            if lanes == 1:
                return FoldedFilter(cfg=cfg, axis=axis, kind=kind, code=code, width=w,
                                    height=h, period=period)
            return LanedFilter(cfg=cfg, axis=axis, kind=kind, code=code, width=w, height=h,
                               period=period, lanes=lanes, share=kind == "gauss")

        def gap(code):
            return gap_fifo(cfg, element_layout(data.ArrayLayout(code, nsig)))

        m.submodules.h_gauss = h_gauss = filt("y", "gauss", t_code)
        m.submodules.h_gap = h_gap = gap(m_code)
        m.submodules.h_gabor = h_gabor = filt("x", "gabor", m_code)
        m.submodules.v_gap = v_gap = gap(t_code)
        m.submodules.v_gauss = v_gauss = filt("x", "gauss", t_code)
        m.submodules.v_gabor = v_gabor = filt("y", "gabor", m_code)

        fork_channels(m, self.i, data.ArrayLayout(t_code, nsig), F, h_gauss.i, v_gap)

        m.d.comb += [h_gap.w_data.eq(h_gauss.o.payload.as_value()),
                     h_gap.w_en.eq(h_gauss.o.valid), h_gauss.o.ready.eq(h_gap.w_rdy),
                     h_gabor.i.payload.eq(h_gap.r_data), h_gabor.i.valid.eq(h_gap.r_rdy),
                     h_gap.r_en.eq(h_gabor.i.ready)]
        m.d.comb += [v_gauss.i.payload.eq(v_gap.r_data), v_gauss.i.valid.eq(v_gap.r_rdy),
                     v_gap.r_en.eq(v_gauss.i.ready)]
        wiring.connect(m, v_gauss.o, v_gabor.i)

        join_channels(m, h_gabor.o, v_gabor.o, self.o)
        return m


def spatial_lanes(cfg: Config, cycles: int) -> int:
    """Filter lanes of the folded stage for ``cycles`` per pixel: 1 from ``ns`` up (and for
    ``cycles = 0``, the stage's minimum), else enough lanes of one ``ns``-cycle (or
    combiner-bound) period each."""
    if cycles <= 0 or cycles >= cfg.ns:
        return 1
    return math.ceil(_laned_period(cfg) / cycles)


def _laned_period(cfg: Config) -> int:
    """Each lane's period: ``ns + 1`` (the Gauss filters' two signals per multiplier) or
    what the Gabor combiners need."""
    return combine_period(cfg, cfg.ns + 1)


def spatial_stage(cfg: Config, cycles: int, form: str = "folded"):
    """The spatial stage class: :class:`FoldedSpatialEnergy` (memory windows walked one
    element a cycle, in lanes below ``ns`` cycles per pixel), or with ``form="parallel"``
    the parallel :class:`~.spatial_energy.SpatialEnergy` (register windows, fewer than
    ``ns`` cycles per pixel)."""
    if form == "parallel":
        if cycles >= cfg.ns:
            raise ValueError(f"the parallel spatial stage is for fewer than ns = {cfg.ns} "
                             f"cycles per pixel, not {cycles}")
        return SpatialEnergy
    if form != "folded":
        raise ValueError(f"spatial form must be 'folded' or 'parallel', not {form!r}")
    return FoldedSpatialEnergy
