"""Temporal Gabor filter bank over the frame history: the second stage of the core."""

from __future__ import annotations

import math

from amaranth.hdl import EnableInserter, Module, Mux, Signal, signed
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from tauflow.model import fixed
from tauflow.model.config import Config
from tauflow.model.fixedpoint import bits_for

from .arith import delay, saturate, sum_tree
from .frame_history import FrameHistory
from .layouts import dog_layout, history_layout, temporal_layout

__all__ = ["TemporalGabor", "temporal_terms", "temporal_schedule"]


def temporal_terms(cfg: Config) -> list[tuple[int, int, int]]:
    """The products of one pixel, ``(output, operand, coefficient)``, grouped by output.

    Outputs: ``f`` is ``re[f]``, ``F + f`` is ``im[f]`` (``F = len(cfg.ft_pos)``).
    Operands (``c = nt // 2``, ``d`` the window oldest first): ``0`` the centre
    ``d[c]``; ``u`` (``1 <= u <= c``) the pair sum ``d[c+u] + d[c-u]``; ``c + u`` the pair
    difference ``d[c-u] - d[c+u]``.  Coefficients are the half from the centre of
    ``fixed.taps(cfg).temporal_re`` / ``.temporal_im``; zero codes take no product (so
    ``im[0]`` has none).
    """
    tp = fixed.taps(cfg)
    c = cfg.nt // 2
    F = len(cfg.ft_pos)
    terms = []
    for f in range(F):
        hr, hi = tp.temporal_re[f, c:], tp.temporal_im[f, c:]
        terms += [(f, u, int(hr[u])) for u in range(c + 1) if hr[u] != 0]
        terms += [(F + f, c + u, int(hi[u])) for u in range(1, c + 1) if hi[u] != 0]
    return terms


def temporal_schedule(cfg: Config, mults: int) -> tuple[int, list[list[tuple[int, int, int]]]]:
    """``(cycles, lanes)``: :func:`temporal_terms` dealt in order to at most ``mults``
    multipliers, ``cycles`` consecutive products each (so each lane's products of one
    output are consecutive)."""
    terms = temporal_terms(cfg)
    mults = max(1, min(int(mults), len(terms)))
    cycles = max(1, math.ceil(len(terms) / mults))
    lanes = [terms[k:k + cycles] for k in range(0, len(terms), cycles)]
    return cycles, lanes


class TemporalGabor(wiring.Component):
    """Real and imaginary temporal Gabor codes of every pixel, bit for bit
    :func:`tauflow.model.fixed.temporal`.

    The window of a pixel is its DoG code in the last ``cfg.nt`` frames, oldest first,
    from a :class:`~.frame_history.FrameHistory` (the ``nt - 1`` older frames in memory,
    the newest the input beat itself).  Its output belongs to the centre frame
    (``nt // 2`` frames back) but leaves with the newest frame's pixel.  From the window,
    a register stage forms the centre word, the ``nt // 2`` pair sums
    ``d[c+u] + d[c-u]`` and the ``nt // 2`` pair differences ``d[c-u] - d[c+u]``, once
    for all frequencies.  Each non-negative frequency ``cfg.ft_pos[f]`` takes
    ``nt // 2 + 1`` real-part and ``nt // 2`` imaginary-part products of these by the
    quantised taps (``fixed.taps(cfg)``), none for the imaginary part of ``fT = 0`` and
    none for a zero coefficient (:func:`temporal_terms`).

    The products are dealt to a bank of ``mults`` multipliers, each doing ``cycles``
    consecutive products per pixel (:func:`temporal_schedule`).  Each multiplier is a
    DSP48E1-style slice: registered operands (pair word and coefficient, ``A`` / ``B``),
    registered product (``M``), and an accumulator (``P``) that starts each output with
    ``A*B`` plus the rounding constant ``2**(s-1)`` (``C`` port) and adds the rest.
    With one product per multiplier (``cycles == 1``) the coefficient is a constant and
    no sequencing is left.  Partial sums of an output from several multipliers meet in a
    registered adder tree; the result is shifted right by
    ``s = fixed.shifts(cfg)["temporal"]`` and saturated to ``cfg.fx.temporal_word`` in the
    output register.  All sums are exact (operand, coefficient, product and accumulator
    widths follow from the formats and taps).

    Cycles per pixel: ``cycles = ceil(T / mults)`` for ``T`` products (``mults >= T``:
    1, one multiplier per product); no per-frame overhead.

    Latency: ``cycles + 7 + L`` cycles from an input transfer to its output beat's
    ``valid`` when the output is not stalled, ``L`` the depth of the adder tree
    (:attr:`latency`).  The whole datapath holds while the output beat waits
    (``o.valid & ~o.ready``); the input takes at most one beat every ``cycles`` cycles.

    Memory: with ``history="onchip"``, :meth:`FrameHistory.memory_bits`,
    ``(nt - 1) * width * height * cfg.fx.dog.width`` bits.  With
    ``history="external"`` none: the windows come in on ``i`` from a frame store outside
    (:class:`~.ddr_history.DdrHistory`).

    Parameters
    ----------
    cfg : Config
    width, height : int
        Frame size.
    mults : int
        Multipliers in the bank (clamped to the number of products).
    history : "onchip" or "external"
        Where the frame history lives (build-time).

    Attributes
    ----------
    i : In(stream.Signature(dog_layout(cfg))) or In(stream.Signature(history_layout(cfg)))
        ``history="onchip"``: DoG codes (``cfg.fx.dog``, signed Q7.4 at the default
        formats), one per pixel in raster order, with ``sof`` / ``eol``.
        ``history="external"``: each pixel's ``nt``-frame window and ``full`` bit
        (:func:`~.layouts.history_layout`) instead; the output ``full`` is the input's.
    o : Out(stream.Signature(temporal_layout(cfg)))
        Per input beat, in order: ``re[f]``, ``im[f]`` (``cfg.fx.temporal``, signed Q7.8)
        of the window ending at that beat, ``full`` (``nt`` frames have been taken since
        reset, so the codes are valid; before that they are don't-care), and the input
        beat's ``sof`` / ``eol``.
    """

    def __init__(self, *, cfg: Config, width: int, height: int, mults: int = 2,
                 history: str = "onchip"):
        if history not in ("onchip", "external"):
            raise ValueError(f"history must be 'onchip' or 'external', got {history!r}")
        self._cfg, self._width, self._height = cfg, width, height
        self._history = history
        self._cycles, self._lanes = temporal_schedule(cfg, mults)
        self._shift = fixed.shifts(cfg)["temporal"]
        layout_in = dog_layout(cfg) if history == "onchip" else history_layout(cfg)
        super().__init__({
            "i": In(stream.Signature(layout_in)),
            "o": Out(stream.Signature(temporal_layout(cfg))),
        })

    @staticmethod
    def cycles_per_pixel(*, cfg: Config, mults: int = 2) -> int:
        """Cycles per pixel of a bank of ``mults`` multipliers."""
        return temporal_schedule(cfg, mults)[0]

    @property
    def cycles(self) -> int:
        """Cycles per pixel."""
        return self._cycles

    @property
    def multipliers(self) -> int:
        """Multipliers actually instantiated."""
        return len(self._lanes)

    def _outputs(self):
        """Per output, the ``(lane, is_first_lane)`` pairs that contribute to it."""
        n_out = 2 * len(self._cfg.ft_pos)
        by_out = [[] for _ in range(n_out)]
        for li, lane in enumerate(self._lanes):
            for o in dict.fromkeys(t[0] for t in lane):
                by_out[o].append(li)
        return by_out

    @property
    def tree_levels(self) -> int:
        """Register levels of the deepest adder tree joining the multipliers' sums."""
        return max((math.ceil(math.log2(len(v))) for v in self._outputs() if v), default=0)

    @property
    def latency(self) -> int:
        """Cycles from an input transfer to the output beat's ``valid`` (no stalls)."""
        return self._cycles + 7 + self.tree_levels

    def _shapes(self):
        """Operand, coefficient and accumulator shapes (exact)."""
        fx = self._cfg.fx
        dmin, dmax = fx.dog.min, fx.dog.max
        ranges = {"centre": (dmin, dmax), "sum": (2 * dmin, 2 * dmax),
                  "dif": (dmin - dmax, dmax - dmin)}
        op_shape = signed(bits_for(min(r[0] for r in ranges.values()),
                                   max(r[1] for r in ranges.values())))
        c = self._cfg.nt // 2
        terms = [t for lane in self._lanes for t in lane]
        coefs = [q for _, _, q in terms] or [0]
        coef_shape = signed(bits_for(min(min(coefs), -1), max(max(coefs), 0)))
        rc = 1 << (self._shift - 1) if self._shift > 0 else 0
        lo = hi = 0
        per_out = {}
        for o, op, q in terms:
            r = ranges["centre"] if op == 0 else ranges["sum"] if op <= c else ranges["dif"]
            a, b = sorted((q * r[0], q * r[1]))
            plo, phi = per_out.get(o, (rc, rc))
            per_out[o] = (plo + a, phi + b)
        for plo, phi in per_out.values():
            lo, hi = min(lo, plo), max(hi, phi)
        # Any subset of an output's products, with or without the constant, lies within
        # [lo - rc, hi + rc].
        acc_shape = signed(bits_for(min(lo - rc, -1), hi + rc))
        prod_shape = signed(op_shape.width + coef_shape.width)
        return op_shape, coef_shape, prod_shape, acc_shape, rc

    def elaborate(self, platform):
        m = Module()
        dp = Module()
        cfg, fx = self._cfg, self._cfg.fx
        c, F = cfg.nt // 2, len(cfg.ft_pos)
        cyc, lanes = self._cycles, self._lanes
        op_shape, coef_shape, prod_shape, acc_shape, rc = self._shapes()

        en = Signal()
        m.d.comb += en.eq(~self.o.valid | self.o.ready)

        # One pixel every `cyc` advancing cycles.
        take = Signal()
        if cyc > 1:
            gap = Signal(range(cyc), init=cyc - 1)
            with dp.If(take):
                dp.d.sync += gap.eq(0)
            with dp.Elif(gap != cyc - 1):
                dp.d.sync += gap.eq(gap + 1)
            m.d.comb += self.i.ready.eq(en & (gap == cyc - 1))
        else:
            m.d.comb += self.i.ready.eq(en)
        m.d.comb += take.eq(self.i.valid & self.i.ready)

        if self._history == "onchip":
            m.submodules.history = hist = FrameHistory(cfg=cfg, width=self._width,
                                                       height=self._height)
            m.d.comb += [hist.en.eq(en), hist.take.eq(take),
                         hist.word.eq(self.i.payload.dog)]
            win, hist_valid, hist_full = hist.window, hist.valid, hist.full
        else:
            # The window arrives with the beat: two registers give it FrameHistory's
            # timing (shown 2 advancing cycles after the take, held until 2 after the next).
            win1 = Signal.like(self.i.payload.win, name="win1")
            full1, v1 = Signal(name="xfull1"), Signal(name="xv1")
            with dp.If(take):
                dp.d.sync += [win1.eq(self.i.payload.win), full1.eq(self.i.payload.full)]
            dp.d.sync += v1.eq(take)
            win = Signal.like(win1, name="win2")
            hist_valid, hist_full = Signal(name="xv2"), Signal(name="xfull2")
            dp.d.sync += [win.eq(win1), hist_valid.eq(v1), hist_full.eq(full1)]

        # Framing, loaded with the pixel and carried along with the history's latency.
        sof1, eol1 = Signal(), Signal()
        with dp.If(take):
            dp.d.sync += [sof1.eq(self.i.payload.sof), eol1.eq(self.i.payload.eol)]
        sof2, eol2 = delay(dp, sof1, 1, name="sof2"), delay(dp, eol1, 1, name="eol2")

        # Stage 3: centre word, pair sums, pair differences.
        ops = [Signal(op_shape, name="centre")]
        ops += [Signal(op_shape, name=f"psum{u}") for u in range(1, c + 1)]
        ops += [Signal(op_shape, name=f"pdif{u}") for u in range(1, c + 1)]
        dp.d.sync += ops[0].eq(win[c])
        for u in range(1, c + 1):
            dp.d.sync += [ops[u].eq(win[c + u] + win[c - u]),
                          ops[c + u].eq(win[c - u] - win[c + u])]
        v3 = delay(dp, hist_valid, 1, name="v3")
        full3 = delay(dp, hist_full, 1, name="full3")
        sof3, eol3 = delay(dp, sof2, 1, name="sof3"), delay(dp, eol2, 1, name="eol3")

        # Multiplier slot sequencer: slot 0 in the cycle the operands of a pixel appear,
        # then one slot per advancing cycle; the operands hold for `cyc` cycles.
        if cyc > 1:
            cnt = Signal(range(cyc))
            busy = Signal()
            slot = Signal(range(cyc))
            act = Signal()
            m.d.comb += [slot.eq(Mux(v3, 0, cnt)), act.eq(v3 | busy)]
            with dp.If(act):
                dp.d.sync += [cnt.eq(Mux(slot == cyc - 1, 0, slot + 1)),
                              busy.eq(slot != cyc - 1)]
            last_slot = act & (slot == cyc - 1)
        else:
            last_slot = v3

        # The pixel's framing travels with its last slot through the multiplier stages.
        done = [last_slot]
        meta = [(full3, sof3, eol3)]
        for k in range(1, 5):
            done.append(delay(dp, done[-1], 1, name=f"done{k}"))
            meta.append(tuple(delay(dp, s, 1, name=f"{n}{k}")
                              for s, n in zip(meta[-1], ("full", "sof", "eol"))))

        by_out = self._outputs()
        first_lane = {o: v[0] for o, v in enumerate(by_out) if v}
        hold = {}
        for li, lane in enumerate(lanes):
            outs = list(dict.fromkeys(t[0] for t in lane))
            a = Signal(op_shape, name=f"a{li}")
            p = Signal(prod_shape, name=f"p{li}")
            acc = Signal(acc_shape, name=f"acc{li}")
            if cyc == 1:
                # One product per lane: constant coefficient, no sequencing.
                (o, op, q), = lane
                dp.d.sync += [a.eq(ops[op]), p.eq(a * q),
                              acc.eq(p + (rc if first_lane[o] == li else 0))]
                h = Signal(acc_shape, name=f"hold{li}_{o}")
                dp.d.sync += h.eq(acc)
                hold[li, o] = h
                continue

            b = Signal(coef_shape, name=f"b{li}")
            first1, round1, last1 = (Signal(name=f"{n}1_{li}")
                                     for n in ("first", "round", "last"))
            osel1 = Signal(range(max(len(outs), 2)), name=f"osel1_{li}")
            with dp.If(act):
                with dp.Switch(slot):
                    for k, (o, op, q) in enumerate(lane):
                        prev = lane[k - 1][0] if k > 0 else None
                        nxt = lane[k + 1][0] if k + 1 < len(lane) else None
                        with dp.Case(k):
                            dp.d.sync += [a.eq(ops[op]), b.eq(q), first1.eq(prev != o),
                                          round1.eq(prev != o and first_lane[o] == li),
                                          last1.eq(nxt != o), osel1.eq(outs.index(o))]
            # Idle slots multiply zero and neither start nor close an output.
            with dp.If(~act | (slot >= len(lane))):
                dp.d.sync += [a.eq(0), b.eq(0), first1.eq(0), round1.eq(0), last1.eq(0)]

            dp.d.sync += p.eq(a * b)
            first2 = delay(dp, first1, 1, name=f"first2_{li}")
            round2 = delay(dp, round1, 1, name=f"round2_{li}")
            last2 = delay(dp, last1, 1, name=f"last2_{li}")
            osel2 = delay(dp, osel1, 1, name=f"osel2_{li}")

            dp.d.sync += acc.eq(Mux(first2, Mux(round2, rc, 0), acc) + p)
            last3 = delay(dp, last2, 1, name=f"last3_{li}")
            osel3 = delay(dp, osel2, 1, name=f"osel3_{li}")
            for k, o in enumerate(outs):
                h = Signal(acc_shape, name=f"hold{li}_{o}")
                with dp.If(last3 & (osel3 == k)):
                    dp.d.sync += h.eq(acc)
                hold[li, o] = h

        levels = self.tree_levels
        s = self._shift
        for o, contrib in enumerate(by_out):
            part, field = (self.o.payload.re, o) if o < F else (self.o.payload.im, o - F)
            if not contrib:
                # No non-zero tap (im at fT = 0): round_shift(0, s) is 0.
                dp.d.sync += part[field].eq(0)
                continue
            tot, lv = sum_tree(dp, [hold[li, o] for li in contrib], name=f"tree{o}")
            tot = delay(dp, tot, levels - lv, name=f"tree{o}_pad")
            dp.d.sync += part[field].eq(saturate(tot >> s, fx.temporal_word))

        vt = delay(dp, done[4], levels, name="vt")
        full_t, sof_t, eol_t = (delay(dp, x, levels, name=f"{n}t")
                                for x, n in zip(meta[4], ("full", "sof", "eol")))
        dp.d.sync += [self.o.valid.eq(vt), self.o.payload.full.eq(full_t),
                      self.o.payload.sof.eq(sof_t), self.o.payload.eol.eq(eol_t)]

        m.submodules.datapath = EnableInserter(en)(dp)
        return m
