"""Spatial Gabor energies of both channels, parallel form: register windows and shared
multipliers fed through operand multiplexers.  The core uses it below ``cfg.ns`` cycles
per pixel (the fast build); from ``ns`` up the folded form (:mod:`.folded`) is several
times smaller (:func:`.folded.spatial_stage`)."""

from __future__ import annotations

import math

from amaranth.hdl import Const, EnableInserter, Module, Mux, Signal, signed
from amaranth.lib import data, stream, wiring
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.lib.wiring import In, Out

from tauflow.model import fixed
from tauflow.model.config import Config
from tauflow.model.fixedpoint import bits_for

from .arith import delay, round_shift, saturate, sum_tree
from .fir import SymmetricFir, fir_schedule
from .layouts import (element_layout, energies_shape, energy_layout, shape_of,
                      temporal_layout, window_layout)
from . import energy_terms as et
from . import streams
from .line_window import LineWindow
from .row_window import RowWindow

__all__ = ["SpatialEnergy", "GaborEnergy", "gabor_terms", "gabor_values", "gabor_plan",
           "gabor_multipliers", "gauss_outputs"]

#: Operand kinds of a Gabor product: the centre element, a pair sum, a pair difference.
CENTRE, PAIR_SUM, PAIR_DIF = 0, 1, 2


def _signals(cfg: Config) -> tuple[int, ...]:
    """Window channel of ``re[f]`` (``f``) and of ``im[f]`` (``F + f - 1``, ``f >= 1``)."""
    return len(cfg.ft_pos), 2 * len(cfg.ft_pos) - 1


def gap_fifo(cfg: Config, layout) -> SyncFIFOBuffered:
    """The queue of ``ns // 2 + 2`` beats of ``layout`` that lets one channel go on while
    the other spends the ``r`` padding steps of a line."""
    return streams.queue(layout, cfg.ns // 2 + 2)


def gauss_outputs(cfg: Config):
    """:class:`~.fir.SymmetricFir` outputs of the spatial Gauss: one per real temporal
    signal (channel ``j`` of ``re[0..F-1], im[1..F-1]``)."""
    g = fixed.taps(cfg).gauss
    return [[(j, g)] for j in range(_signals(cfg)[1])]


def gabor_terms(cfg: Config) -> list[tuple[int, int, int, int, int]]:
    """The Gabor products of one pixel of a channel, grouped by sum:
    ``(sum, channel, kind, k, coefficient)``.

    Sum ``4 g + part`` (``4 = len(PARTS)``) is product ``part`` (:data:`~.energy_terms.PARTS`) of group ``g``
    (:func:`~.energy_terms.groups`, :mod:`.energy_terms`), of the element channel
    :func:`~.energy_terms.part_signal`, each as the model's ``y[o] = sum_k h[k] x[o + r -
    k]``.  With the window ``win[r + u] = x[o + u]``: the real taps (symmetric) take the
    centre ``win[r]`` and the pair sums ``win[r - k] + win[r + k]``, the imaginary taps
    (antisymmetric, zero centre) the pair differences ``win[r - k] - win[r + k]``, by the
    coefficient ``h[r + k]``.  Zero coefficients take no product.
    """
    tp = fixed.taps(cfg)
    r = cfg.ns // 2
    terms = []
    for g, (f, s) in enumerate(et.groups(cfg)):
        taps = {"re": tp.gabor_re[s, r:], "im": tp.gabor_im[s, r:]}
        for part in range(len(et.PARTS)):
            ch = et.part_signal(cfg, f, part)
            if ch is None:
                continue
            h, o = taps[et.part_filter(part)], len(et.PARTS) * g + part
            if et.part_filter(part) == "re":
                terms += [(o, ch, CENTRE if k == 0 else PAIR_SUM, k, int(h[k]))
                          for k in range(r + 1) if h[k] != 0]
            else:
                terms += [(o, ch, PAIR_DIF, k, int(h[k])) for k in range(1, r + 1) if h[k] != 0]
    return terms


def gabor_values(cfg: Config) -> list[tuple[int, int, tuple[int, int], tuple[int, int]]]:
    """The complex spatial outputs of a channel (:func:`~.energy_terms.group_values`,
    :func:`tauflow.model.fixed._energies`): ``(feature, sign, re, im)`` with ``re``,
    ``im`` triples ``(sum a, sum b or None, sign of b)`` meaning ``a + sign * b`` over
    :func:`gabor_terms`' sums, in feature order (:func:`~.energy_terms.feature_index`)."""
    out = []
    for g, (f, s) in enumerate(et.groups(cfg)):
        def sums(term):
            a, b, sign = term
            n = len(et.PARTS)
            return (n * g + a, None if b is None else n * g + b, sign)
        out += [(et.feature_index(cfg, f, s, sign), sign, sums(re), sums(im))
                for sign, re, im in et.group_values(f)]
    return sorted(out)


def _deal(n_items: int, per_lane: int) -> list[range]:
    per_lane = max(1, per_lane)
    return [range(k, min(k + per_lane, n_items)) for k in range(0, n_items, per_lane)]


def gabor_plan(cfg: Config, cycles: int):
    """``(cycles, lanes, squarer lanes, squarer slots)`` of a :class:`GaborEnergy` asked
    for ``cycles`` per window: :func:`gabor_terms` dealt in order to
    ``ceil(T / cycles)`` multipliers; the energies (:func:`gabor_values`) to squarers of
    ``floor(cycles / 2)`` energies (``2`` squares each), or two squarers per energy when
    ``cycles == 1``."""
    terms = gabor_terms(cfg)
    lanes = max(1, math.ceil(len(terms) / max(1, cycles)))
    mac_cyc = math.ceil(len(terms) / lanes)
    mac = [terms[k:k + mac_cyc] for k in range(0, len(terms), mac_cyc)]
    n_e = len(gabor_values(cfg))
    if cycles <= 1:
        sq_lanes, sq_slots = [range(e, e + 1) for e in range(n_e)], 1
    else:
        per = min(cycles // 2, n_e)
        n_sq = math.ceil(n_e / per)
        per = math.ceil(n_e / n_sq)
        sq_lanes, sq_slots = _deal(n_e, per), 2 * per
    return max(mac_cyc, sq_slots), mac, sq_lanes, sq_slots


def gabor_multipliers(cfg: Config, cycles: int) -> int:
    """Multipliers of a :class:`GaborEnergy`: Gabor products plus squarers."""
    _, mac, sq_lanes, sq_slots = gabor_plan(cfg, cycles)
    return len(mac) + len(sq_lanes) * (2 if sq_slots == 1 else 1)


class GaborEnergy(wiring.Component):
    """Gabor along a window of Gauss outputs, then energies: one channel's back half.

    For each window (``win[r + u]`` the element ``u`` along the channel's direction, each
    element the ``2F - 1`` real signals in ``cfg.fx.spatial_mid``), the products of
    :func:`gabor_terms` are dealt in order to a bank of multipliers, ``cycles``
    consecutive ones each (an output may span two multipliers).  Each multiplier is a
    DSP48E1-style slice: registered operands (the two window elements, ``A`` / ``D``), a
    registered pre-adder (``AD``: pair sum or difference), registered product (``M``)
    and an accumulator (``P``); a sum's partial results from several multipliers meet in
    a registered adder tree.  Then, registered: sums and differences of the four
    products (:func:`gabor_values`), rounding by ``shifts["spatial"]``, saturation to
    ``cfg.fx.spatial``, into a bank held for the squarers: ``floor(cycles / 2)``
    energies per squarer (two squares each), both squares at once when ``cycles == 1``.
    The energies go straight into the output register, exact
    (:func:`~tauflow.model.fixed.energy_format`).

    Cycles per window: ``cycles`` (:attr:`cycles`); the window is held on ``i`` for that
    long.  The whole datapath holds while the output beat waits.

    Parameters
    ----------
    cfg : Config
    cycles : int
        Cycles per window wanted (the bank is sized for it; :attr:`cycles` may be less).

    Attributes
    ----------
    i : In(stream.Signature(window_layout(ArrayLayout(shape_of(cfg.fx.spatial_mid), 2F-1), ns)))
    o : Out(stream.Signature(element_layout(energies_shape(cfg))))
        Latency: :attr:`latency` cycles from the window's transfer to ``o.valid``.
    """

    def __init__(self, *, cfg: Config, cycles: int):
        self._cfg, self._req = cfg, cycles
        self._cycles, self._lanes, self._sq_lanes, self._sq_slots = gabor_plan(cfg, cycles)
        self._values = gabor_values(cfg)
        elem = data.ArrayLayout(shape_of(cfg.fx.spatial_mid), _signals(cfg)[1])
        super().__init__({
            "i": In(stream.Signature(window_layout(elem, cfg.ns))),
            "o": Out(stream.Signature(element_layout(energies_shape(cfg)))),
        })

    @property
    def cycles(self) -> int:
        """Cycles per window."""
        return self._cycles

    @property
    def multipliers(self) -> int:
        """Multipliers: Gabor products plus squarers."""
        return gabor_multipliers(self._cfg, self._req)

    def _by_sum(self):
        n_sum = len(et.PARTS) * len(et.groups(self._cfg))
        by = [[] for _ in range(n_sum)]
        for li, lane in enumerate(self._lanes):
            for o in dict.fromkeys(t[0] for t in lane):
                by[o].append(li)
        return by

    @property
    def tree_levels(self) -> int:
        return max((math.ceil(math.log2(len(v))) for v in self._by_sum() if v), default=0)

    @property
    def latency(self) -> int:
        """Cycles from the window's transfer (its last cycle on ``i``) to ``o.valid``."""
        # operands, pre-add, product, accumulate, hold, tree, sums, round, saturate,
        # then the squarers' slots and three register stages.
        return 5 + self.tree_levels + 3 + self._sq_slots + 2

    def _shapes(self):
        fx = self._cfg.fx
        lo, hi = fx.spatial_mid.min, fx.spatial_mid.max
        rng = {CENTRE: (lo, hi), PAIR_SUM: (2 * lo, 2 * hi), PAIR_DIF: (lo - hi, hi - lo)}
        op = signed(bits_for(lo - hi, hi - lo))
        terms = [t for lane in self._lanes for t in lane]
        coefs = [t[4] for t in terms] or [0]
        coef = signed(bits_for(min(min(coefs), -1), max(max(coefs), 0)))
        per = {}
        for o, _, kind, _, q in terms:
            a, b = sorted((q * rng[kind][0], q * rng[kind][1]))
            plo, phi = per.get(o, (0, 0))
            per[o] = (plo + a, phi + b)
        alo = min([v[0] for v in per.values()] + [-1])
        ahi = max([v[1] for v in per.values()] + [0])
        acc = signed(bits_for(alo, ahi))
        pair = signed(bits_for(2 * alo - ahi, 2 * ahi - alo))
        return op, coef, acc, pair

    def elaborate(self, platform):
        m = Module()
        dp = Module()
        cfg, fx = self._cfg, self._cfg.fx
        r = cfg.ns // 2
        cyc = self._cycles
        op_shape, coef_shape, acc_shape, pair_shape = self._shapes()
        mid_shape = shape_of(fx.spatial_mid)
        sp_shape = shape_of(fx.spatial)
        s_sp = fixed.shifts(cfg)["spatial"]

        en = Signal()
        m.d.comb += en.eq(~self.o.valid | self.o.ready)

        # The window stays on the input for `cyc` cycles, one slot each.
        win = self.i.payload.win
        slot = Signal(range(cyc), name="slot") if cyc > 1 else Const(0, 1)
        last = slot == cyc - 1
        if cyc > 1:
            with dp.If(self.i.valid):
                dp.d.sync += slot.eq(Mux(last, 0, slot + 1))
        m.d.comb += self.i.ready.eq(en & last)

        done1 = Signal()
        sof1, eol1 = Signal(), Signal()
        dp.d.sync += [done1.eq(self.i.valid & last), sof1.eq(self.i.payload.sof),
                      eol1.eq(self.i.payload.eol)]

        by_sum = self._by_sum()
        hold = {}
        for li, lane in enumerate(self._lanes):
            outs = list(dict.fromkeys(t[0] for t in lane))
            a_lo = Signal(mid_shape, name=f"lo{li}")
            a_hi = Signal(mid_shape, name=f"hi{li}")
            dif = Signal(name=f"dif{li}")
            b = Signal(coef_shape, name=f"b{li}")
            first1, last1 = Signal(name=f"first1_{li}"), Signal(name=f"last1_{li}")
            osel1 = Signal(range(max(len(outs), 2)), name=f"osel1_{li}")
            with dp.Switch(slot):
                for k, (o, ch, kind, u, q) in enumerate(lane):
                    prev = lane[k - 1][0] if k > 0 else None
                    nxt = lane[k + 1][0] if k + 1 < len(lane) else None
                    with dp.Case(k):
                        dp.d.sync += [a_lo.eq(win[r - u][ch]),
                                      a_hi.eq(0 if kind == CENTRE else win[r + u][ch]),
                                      dif.eq(kind == PAIR_DIF), b.eq(q),
                                      first1.eq(prev != o), last1.eq(nxt != o),
                                      osel1.eq(outs.index(o))]
            # Idle slots multiply zero and neither start nor close a sum.
            if len(lane) < cyc:
                with dp.If(slot >= len(lane)):
                    dp.d.sync += [a_lo.eq(0), a_hi.eq(0), b.eq(0), first1.eq(0),
                                  last1.eq(0)]
            with dp.If(~self.i.valid):
                dp.d.sync += [first1.eq(0), last1.eq(0)]

            a2 = Signal(op_shape, name=f"ad{li}")
            b2 = delay(dp, b, 1, name=f"b2_{li}")
            dp.d.sync += a2.eq(Mux(dif, a_lo - a_hi, a_lo + a_hi))
            p3 = Signal(acc_shape, name=f"p{li}")
            dp.d.sync += p3.eq(a2 * b2)
            first3 = delay(dp, first1, 2, name=f"first_{li}")
            last4 = delay(dp, last1, 3, name=f"last_{li}")
            osel4 = delay(dp, osel1, 3, name=f"osel_{li}")
            acc = Signal(acc_shape, name=f"acc{li}")
            dp.d.sync += acc.eq(Mux(first3, 0, acc) + p3)
            for k, o in enumerate(outs):
                h = Signal(acc_shape, name=f"hold{li}_{o}")
                with dp.If(last4 & (osel4 == k)):
                    dp.d.sync += h.eq(acc)
                hold[li, o] = h
        done5 = delay(dp, done1, 4, name="done")
        meta5 = [delay(dp, v, 4, name=n) for v, n in ((sof1, "sof"), (eol1, "eol"))]

        levels = self.tree_levels
        sums = {}
        for o, contrib in enumerate(by_sum):
            if contrib:
                tot, lv = sum_tree(dp, [hold[li, o] for li in contrib], name=f"tree{o}")
                sums[o] = delay(dp, tot, levels - lv, name=f"tree{o}_pad")

        # Sums and differences of products, rounding, saturation (one register each).
        def combine(a, b_, sign, name):
            v = Signal(pair_shape, name=name)
            term = sums[a] if a in sums else 0
            if b_ is not None and b_ in sums:
                term = term + sums[b_] if sign > 0 else term - sums[b_]
            dp.d.sync += v.eq(term)
            rnd = Signal(pair_shape, name=f"{name}_rnd")
            dp.d.sync += rnd.eq(round_shift(v, s_sp))
            return rnd

        rounded = []
        for k, (_, _, re_, im_) in enumerate(self._values):
            rounded.append((combine(*re_, name=f"re{k}"), combine(*im_, name=f"im{k}")))
        cap = delay(dp, done5, levels + 2, name="cap")
        meta_c = [delay(dp, v, levels + 2, name=f"{n}_c") for v, n in zip(meta5, "se")]
        bank = []
        for k, (rr, ii) in enumerate(rounded):
            vr = Signal(sp_shape, name=f"vre{k}")
            vi = Signal(sp_shape, name=f"vim{k}")
            with dp.If(cap):
                dp.d.sync += [vr.eq(saturate(rr, fx.spatial)), vi.eq(saturate(ii, fx.spatial))]
            bank.append((vr, vi))
        sof_v, eol_v = Signal(), Signal()
        with dp.If(cap):
            dp.d.sync += [sof_v.eq(meta_c[0]), eol_v.eq(meta_c[1])]

        # Squarers: the bank holds for `cyc` cycles, the squarers take `sq_slots`.
        fresh = delay(dp, cap, 1, name="fresh")
        sq_shape = signed(2 * sp_shape.width)
        energies = self.o.payload.data
        out_ready = Signal()
        if self._sq_slots == 1:
            op_valid = delay(dp, fresh, 1, name="sqv1")
            sq_valid = delay(dp, op_valid, 1, name="sqv2")
            for (e_idx,) in (tuple(la) for la in self._sq_lanes):
                ra = Signal(sp_shape, name=f"sqa{e_idx}")
                ia = Signal(sp_shape, name=f"sqb{e_idx}")
                dp.d.sync += [ra.eq(bank[e_idx][0]), ia.eq(bank[e_idx][1])]
                rs = Signal(sq_shape, name=f"sqr{e_idx}")
                is_ = Signal(sq_shape, name=f"sqi{e_idx}")
                dp.d.sync += [rs.eq(ra * ra), is_.eq(ia * ia)]
                with dp.If(sq_valid):
                    dp.d.sync += energies[self._values[e_idx][0]].eq(rs + is_)
            m.d.comb += out_ready.eq(sq_valid)
            sof_o, eol_o = delay(dp, sof_v, 2, name="sof_o"), delay(dp, eol_v, 2, name="eol_o")
        else:
            n_sl = self._sq_slots
            cnt = Signal(range(n_sl), name="sq_cnt")
            busy = Signal(name="sq_busy")
            sslot = Signal(range(n_sl), name="sq_slot")
            act = Signal(name="sq_act")
            m.d.comb += [sslot.eq(Mux(fresh, 0, cnt)), act.eq(fresh | busy)]
            with dp.If(act):
                dp.d.sync += [cnt.eq(Mux(sslot == n_sl - 1, 0, sslot + 1)),
                              busy.eq(sslot != n_sl - 1)]
            end1 = Signal(name="sq_end1")
            dp.d.sync += end1.eq(act & (sslot == n_sl - 1))
            end2 = delay(dp, end1, 1, name="sq_end2")
            m.d.comb += out_ready.eq(end2)
            sof1_, eol1_ = Signal(name="sq_sof1"), Signal(name="sq_eol1")
            dp.d.sync += [sof1_.eq(sof_v), eol1_.eq(eol_v)]
            sof_o, eol_o = delay(dp, sof1_, 1, name="sof_o"), delay(dp, eol1_, 1, name="eol_o")
            for qi, lane in enumerate(self._sq_lanes):
                lane = list(lane)
                opnd = Signal(sp_shape, name=f"sq{qi}_op")
                part1 = Signal(name=f"sq{qi}_part1")
                wr1 = Signal(name=f"sq{qi}_wr1")
                esel1 = Signal(range(max(len(lane), 2)), name=f"sq{qi}_e1")
                dp.d.sync += [wr1.eq(0), part1.eq(0)]
                with dp.If(act):
                    with dp.Switch(sslot):
                        for k, e_idx in enumerate(lane):
                            for part in (0, 1):
                                with dp.Case(2 * k + part):
                                    dp.d.sync += [opnd.eq(bank[e_idx][part]),
                                                  part1.eq(part), wr1.eq(part == 1),
                                                  esel1.eq(k)]
                sq = Signal(sq_shape, name=f"sq{qi}_sq")
                dp.d.sync += sq.eq(opnd * opnd)
                wr2 = delay(dp, wr1, 1, name=f"sq{qi}_wr2")
                part2 = delay(dp, part1, 1, name=f"sq{qi}_part2")
                esel2 = delay(dp, esel1, 1, name=f"sq{qi}_e2")
                acc = Signal(sq_shape, name=f"sq{qi}_acc")
                with dp.If(~part2):
                    dp.d.sync += acc.eq(sq)
                with dp.If(wr2):
                    with dp.Switch(esel2):
                        for k, e_idx in enumerate(lane):
                            with dp.Case(k):
                                dp.d.sync += energies[self._values[e_idx][0]].eq(acc + sq)

        # The bank's framing, read with its last squares and carried along with them.
        dp.d.sync += self.o.valid.eq(out_ready)
        with dp.If(out_ready):
            dp.d.sync += [self.o.payload.sof.eq(sof_o), self.o.payload.eol.eq(eol_o)]

        m.submodules.datapath = EnableInserter(en)(dp)
        return m


class SpatialEnergy(wiring.Component):
    """Spatial Gabor energies of both channels of every pixel, bit for bit
    :func:`tauflow.model.fixed.spatial_energy` on the whole frame (zero padding outside).

    The ``2F - 1`` real temporal signals (``re[0..F-1]``, ``im[1..F-1]``; ``im[0]`` is 0
    and not filtered) go to both channels (a fork that waits for both).

    * Horizontal channel: Gauss(y) over ``ns - 1`` line buffers
      (:class:`~.line_window.LineWindow`, one memory of ``width`` words of
      ``(ns - 1) (2F - 1)`` codes of ``cfg.fx.temporal``, read latency 1) and a
      :class:`~.fir.SymmetricFir` (pre-added pairs) -> ``shifts["spatial_mid"]``, saturate to
      ``cfg.fx.spatial_mid``; a FIFO of ``ns // 2 + 2`` beats; Gabor(x) over a shift
      register (:class:`~.row_window.RowWindow`) and :class:`GaborEnergy`.
    * Vertical channel: a FIFO of ``ns // 2 + 2`` beats; Gauss(x) over a shift register
      and a :class:`~.fir.SymmetricFir` -> ``spatial_mid``; Gabor(y) over ``ns - 1`` line
      buffers of those (``(ns - 1) (2F - 1)`` codes of ``cfg.fx.spatial_mid`` per word) and
      :class:`GaborEnergy`.
    * A join: one output beat when both channels have the pixel.

    The FIFOs let one channel go on while the other's shift register emits the ``r``
    padding columns of a line (``r = ns // 2``); at the end of a frame the line windows
    generate the ``r`` padding rows themselves, so a frame's last beat leaves without
    the next frame.  Every multiplier has registered operands and product.

    Cycles per pixel: :attr:`cycles` (:meth:`cycles_per_pixel`, at most the ``cycles``
    asked for; each bank has ``ceil(products / cycles)`` multipliers: per channel the
    Gauss and Gabor banks and the squarers, :meth:`multipliers_of`), plus per frame
    at most about ``(r + 2) * width * cycles`` while the line windows fill and drain
    (the horizontal channel takes no new frame until its padding rows are out).

    Latency (no stalls): pixel ``(y, x)`` needs input pixel ``(y + r, x + r)`` (zeros
    generated beyond the frame).  Inside the stage each channel spends
    ``6 + ceil(log2(Gauss multipliers))`` cycles in the Gauss filter
    (:attr:`SymmetricFir.latency`) and :attr:`GaborEnergy.latency` in the Gabor and
    squarers (``levels + squarer slots + 10``), besides the windows (2 and 1 cycles)
    and FIFOs; compute-bound (more than one cycle per pixel) the input runs ahead of the
    output by up to the FIFO depth, so the output of ``(y, x)`` trails the input of
    ``(y + r, x + r)`` by a few ``cycles`` periods (the tests print the measured range).

    Memory (:meth:`memory_bits`): the two line windows, ``(ns - 1) * width * (2F - 1) *
    (temporal + spatial_mid bits)`` (one ``amaranth.lib.memory.Memory`` each, words of
    ``(ns - 1) (2F - 1)`` codes, read latency 1); plus two FIFOs of ``r + 2`` beats of
    the channel's codes (:func:`gap_fifo`) and the shift registers of the row windows
    (``ns (2F - 1)`` codes each).

    Parameters
    ----------
    cfg : Config
    width, height : int
        Frame size.
    cycles : int
        Cycles per pixel wanted (sets the multiplier banks).

    Attributes
    ----------
    i : In(stream.Signature(temporal_layout(cfg)))
        Temporal Gabor codes (``cfg.fx.temporal``, signed Q7.8) of each pixel in raster
        order, with ``sof`` / ``eol``; ``full`` is not used.
    o : Out(stream.Signature(energy_layout(cfg)))
        ``ex``, ``ey``: the ``cfg.n_features`` energies of each channel
        (:func:`~tauflow.model.fixed.energy_format`, unsigned Q16.20), feature
        ``iT * len(fs) + iS``, ``fT`` ascending; ``sof`` / ``eol`` regenerated from the
        frame size.
    """

    def __init__(self, *, cfg: Config, width: int, height: int, cycles: int = 58):
        self._cfg, self._width, self._height = cfg, width, height
        self._gauss_out = gauss_outputs(cfg)
        self._mg = self.gauss_mults(cfg=cfg, cycles=cycles)
        self._gauss_cycles = fir_schedule(size=cfg.ns, outputs=self._gauss_out,
                                          mults=self._mg)[0]
        self._req = cycles
        self._gabor_cycles = gabor_plan(cfg, cycles)[0]
        self._gabor_mults = gabor_multipliers(cfg, cycles)
        super().__init__({
            "i": In(stream.Signature(temporal_layout(cfg))),
            "o": Out(stream.Signature(energy_layout(cfg))),
        })

    @staticmethod
    def gauss_mults(*, cfg: Config, cycles: int) -> int:
        n = sum(1 for _ in fir_schedule(size=cfg.ns, outputs=gauss_outputs(cfg),
                                        mults=1)[1][0])
        return max(1, math.ceil(n / max(1, cycles)))

    @staticmethod
    def cycles_per_pixel(*, cfg: Config, cycles: int = 58) -> int:
        """Cycles per pixel of the stage asked for ``cycles`` (without the per-frame
        fill and drain)."""
        mg = SpatialEnergy.gauss_mults(cfg=cfg, cycles=cycles)
        return max(fir_schedule(size=cfg.ns, outputs=gauss_outputs(cfg), mults=mg)[0],
                   gabor_plan(cfg, cycles)[0])

    @staticmethod
    def multipliers_of(*, cfg: Config, cycles: int = 58) -> int:
        """Multipliers of both channels of the stage asked for ``cycles``."""
        return 2 * (SpatialEnergy.gauss_mults(cfg=cfg, cycles=cycles)
                    + gabor_multipliers(cfg, cycles))

    @property
    def cycles(self) -> int:
        """Cycles per pixel (without the per-frame fill and drain)."""
        return max(self._gauss_cycles, self._gabor_cycles)

    @property
    def multipliers(self) -> int:
        """Multipliers of both channels."""
        return 2 * (self._mg + self._gabor_mults)

    @staticmethod
    def memory_bits(*, cfg: Config, width: int) -> int:
        """Line-buffer bits of both channels."""
        n = _signals(cfg)[1]
        return (cfg.ns - 1) * width * n * (cfg.fx.temporal.width + cfg.fx.spatial_mid.width)

    def elaborate(self, platform):
        m = Module()
        cfg, fx = self._cfg, self._cfg.fx
        n, w, h = cfg.ns, self._width, self._height
        F, n_sig = _signals(cfg)
        sh = fixed.shifts(cfg)
        t_elem = data.ArrayLayout(shape_of(fx.temporal), n_sig)
        m_elem = data.ArrayLayout(shape_of(fx.spatial_mid), n_sig)

        def gauss():
            return SymmetricFir(size=n, shape=shape_of(fx.temporal), channels=n_sig,
                                outputs=self._gauss_out, shift=sh["spatial_mid"],
                                fmt=fx.spatial_mid, mults=self._mg)

        def gap(layout):
            return gap_fifo(cfg, layout)

        def fifo_link(fifo, src, dst):
            m.d.comb += [fifo.w_data.eq(src.payload.as_value()), fifo.w_en.eq(src.valid),
                         src.ready.eq(fifo.w_rdy), dst.payload.eq(fifo.r_data),
                         dst.valid.eq(fifo.r_rdy), fifo.r_en.eq(dst.ready)]

        m.submodules.h_ywin = h_ywin = LineWindow(size=n, elem=t_elem, width=w, height=h)
        m.submodules.h_gauss = h_gauss = gauss()
        m.submodules.h_gap = h_gap = gap(element_layout(m_elem))
        m.submodules.h_xwin = h_xwin = RowWindow(size=n, elem=m_elem, width=w, height=h)
        m.submodules.h_gabor = h_gabor = GaborEnergy(cfg=cfg, cycles=self._req)
        m.submodules.v_gap = v_gap = gap(element_layout(t_elem))
        m.submodules.v_xwin = v_xwin = RowWindow(size=n, elem=t_elem, width=w, height=h)
        m.submodules.v_gauss = v_gauss = gauss()
        m.submodules.v_ywin = v_ywin = LineWindow(size=n, elem=m_elem, width=w, height=h)
        m.submodules.v_gabor = v_gabor = GaborEnergy(cfg=cfg, cycles=self._req)

        fork_channels(m, self.i, t_elem, F, h_ywin.i, v_gap)

        wiring.connect(m, h_ywin.o, h_gauss.i)
        fifo_link(h_gap, h_gauss.o, h_xwin.i)
        wiring.connect(m, h_xwin.o, h_gabor.i)

        m.d.comb += [v_xwin.i.payload.eq(v_gap.r_data), v_xwin.i.valid.eq(v_gap.r_rdy),
                     v_gap.r_en.eq(v_xwin.i.ready)]
        wiring.connect(m, v_xwin.o, v_gauss.i)
        wiring.connect(m, v_gauss.o, v_ywin.i)
        wiring.connect(m, v_ywin.o, v_gabor.i)

        join_channels(m, h_gabor.o, v_gabor.o, self.o)
        return m


def fork_channels(m, src, elem_layout, n_pos: int, h_sink, v_fifo):
    """The temporal beat on ``src`` (``re[0..F-1]``, ``im[1..F-1]`` as the ``2F - 1``
    elements of ``elem_layout``, ``F = n_pos``) to both channels: the stream ``h_sink``
    and the queue ``v_fifo`` (:func:`.streams.fork`: each takes it once, the input moves
    when both have)."""
    elem = Signal(element_layout(elem_layout))
    for j in range(2 * n_pos - 1):
        v = src.payload.re[j] if j < n_pos else src.payload.im[j - n_pos + 1]
        m.d.comb += elem.data[j].eq(v)
    m.d.comb += [elem.sof.eq(src.payload.sof), elem.eol.eq(src.payload.eol),
                 h_sink.payload.eq(elem), v_fifo.w_data.eq(elem.as_value())]
    streams.fork(m, src.valid, src.ready, [(h_sink.valid, h_sink.ready),
                                           (v_fifo.w_en, v_fifo.w_rdy)])


def join_channels(m, h_src, v_src, dst):
    """Both channels' energies of a pixel (streams ``h_src``, ``v_src``) leave together
    on ``dst`` (:func:`~.layouts.energy_layout`, :func:`.streams.join`); the framing is
    the horizontal one's."""
    m.d.comb += [
        dst.payload.ex.eq(h_src.payload.data),
        dst.payload.ey.eq(v_src.payload.data),
        dst.payload.sof.eq(h_src.payload.sof),
        dst.payload.eol.eq(h_src.payload.eol),
    ]
    streams.join(m, [h_src, v_src], dst.valid, dst.ready)
