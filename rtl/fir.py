"""Symmetric FIR over a window, on a shared bank of multipliers."""

from __future__ import annotations

import math

import numpy as np
from amaranth.hdl import Const, EnableInserter, Module, Mux, Shape, Signal, signed
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from tauflow.model.config import Fmt
from tauflow.model.fixedpoint import bits_for

from .arith import delay, interval, round_shift, saturate, sum_tree
from .layouts import element_layout, shape_of, window_layout

__all__ = ["SymmetricFir", "fir_schedule"]


def fir_schedule(*, size: int, outputs, mults: int, channels: int | None = None):
    """``(cycles, lanes)``: the products ``(output, channel, k, coefficient)`` of a
    :class:`SymmetricFir` (pre-added pairs, zero coefficients dropped) dealt to
    ``mults`` multipliers, ``cycles`` per multiplier."""
    c = size // 2
    terms = []
    for o, out_terms in enumerate(outputs):
        for ch, taps_ in out_terms:
            q = [int(v) for v in np.asarray(taps_)]
            if len(q) != size or q != q[::-1]:
                raise ValueError("taps must have the window's length and be symmetric")
            if ch < 0 or (channels is not None and ch >= channels):
                raise ValueError(f"no channel {ch}")
            terms += [(o, ch, k, q[c + k]) for k in range(c + 1) if q[c + k] != 0]
    mults = max(1, min(mults, len(terms)))
    cycles = max(1, math.ceil(len(terms) / mults))
    return cycles, [terms[k * cycles:(k + 1) * cycles] for k in range(mults)]


class SymmetricFir(wiring.Component):
    """Dot products of a window with exactly symmetric taps, pre-adding each pair.

    Each output ``o`` is ``saturate(round_shift(sum over its terms (channel, taps) of
    sum_k taps[k] * win[k][channel], shift), fmt)``.  Because ``taps[c - k] ==
    taps[c + k]`` (``c = size // 2``), the pair ``win[c - k] + win[c + k]`` is added
    first and multiplied once by ``taps[c + k]``; zero coefficients take no slot.  The
    ``T`` remaining products of all outputs are spread over ``mults`` multipliers, each
    doing ``cycles = ceil(T / mults)`` of them per window, one per cycle; a window is
    held on the input (``i.ready`` low) for ``cycles`` cycles.  Every multiplier has
    registered inputs and its product registered twice (a DSP48E1's A/B, M and P
    registers: fully pipelined); per-multiplier partial sums meet in a registered adder
    tree, whose total is rounded into a register and saturated into the output
    register.  Accumulators are exact (their width follows from the taps
    and the input shape).

    Throughput: ``cycles`` cycles per window.

    Parameters
    ----------
    size : int
        Window length, odd.
    shape : shape
        Element shape of every channel.
    channels : int
        Channels per window element.
    outputs : sequence of sequence of (int, array)
        Per output, its terms: a channel index and ``size`` integer taps (signs
        included), exactly symmetric.
    shift : int
        Rounding right shift of every output.
    fmt : Fmt
        Output format (saturation).
    mults : int
        Multipliers.

    Attributes
    ----------
    i : In(stream.Signature(window_layout(ArrayLayout(shape, channels), size)))
        Windows.
    o : Out(stream.Signature(element_layout(ArrayLayout(shape_of(fmt), len(outputs)))))
        Outputs, with the window's framing bits.  Latency: valid ``6 + ceil(log2(mults))``
        cycles after the window is taken.
    """

    def __init__(self, *, size: int, shape, channels: int, outputs, shift: int, fmt: Fmt,
                 mults: int = 1):
        self._cycles, self._lanes = fir_schedule(size=size, outputs=outputs, mults=mults,
                                                 channels=channels)
        terms = [t for lane in self._lanes for t in lane]
        self._size, self._shape, self._channels = size, Shape.cast(shape), channels
        self._n_out, self._shift, self._fmt = len(outputs), shift, fmt

        lo, hi = interval(self._shape)
        acc_lo = acc_hi = 0
        for o_, ch, k, q in terms:
            p_lo, p_hi = (lo, hi) if k == 0 else (2 * lo, 2 * hi)
            acc_lo += min(q * p_lo, q * p_hi)
            acc_hi += max(q * p_lo, q * p_hi)
        self._acc_shape = signed(bits_for(min(acc_lo, -1), acc_hi))
        self._coef_shape = signed(bits_for(min(min((t[3] for t in terms), default=0), -1),
                                           max((t[3] for t in terms), default=0)))
        elem = data.ArrayLayout(self._shape, channels)
        super().__init__({
            "i": In(stream.Signature(window_layout(elem, size))),
            "o": Out(stream.Signature(element_layout(
                data.ArrayLayout(shape_of(fmt), len(outputs))))),
        })

    @property
    def cycles(self) -> int:
        """Cycles per window."""
        return self._cycles

    @property
    def latency(self) -> int:
        """Cycles from taking a window to its output beat being valid."""
        return 6 + math.ceil(math.log2(len(self._lanes)))

    def elaborate(self, platform):
        m = Module()
        dp = Module()
        c, cyc = self._size // 2, self._cycles
        win = self.i.payload.win
        pair_shape = Shape(self._shape.width + 1, self._shape.signed)

        en = Signal()
        m.d.comb += en.eq(~self.o.valid | self.o.ready)

        slot = Signal(range(cyc)) if cyc > 1 else Const(0, 1)
        last = slot == cyc - 1
        if cyc > 1:
            with dp.If(self.i.valid):
                dp.d.sync += slot.eq(Mux(last, 0, slot + 1))
        m.d.comb += self.i.ready.eq(en & last)

        # Stage 1: operands (pre-added pair, coefficient); stage 2: product (M); stage 3:
        # the product registered again (the DSP48E1's P register); stage 4:
        # per-multiplier accumulators, one per output.
        v1, first1, last1 = Signal(), Signal(), Signal()
        sof1, eol1 = Signal(), Signal()
        dp.d.sync += [v1.eq(self.i.valid), first1.eq(slot == 0), last1.eq(last),
                      sof1.eq(self.i.payload.sof), eol1.eq(self.i.payload.eol)]
        v2, first2, last2 = delay(dp, v1, 2, name="v2"), delay(dp, first1, 2, name="f2"), \
            delay(dp, last1, 2, name="l2")
        sof2, eol2 = delay(dp, sof1, 2, name="sof2"), delay(dp, eol1, 2, name="eol2")

        accs = [[] for _ in range(self._n_out)]
        for li, lane in enumerate(self._lanes):
            a = Signal(pair_shape, name=f"a{li}")
            b = Signal(self._coef_shape, name=f"b{li}")
            sel1 = Signal(range(max(self._n_out, 2)), name=f"sel1_{li}")
            with dp.Switch(slot):
                for s, (o, ch, k, q) in enumerate(lane):
                    with dp.Case(s):
                        lo_ = win[c - k][ch]
                        dp.d.sync += [a.eq(lo_ if k == 0 else lo_ + win[c + k][ch]),
                                      b.eq(q), sel1.eq(o)]
                with dp.Default():
                    dp.d.sync += [a.eq(0), b.eq(0), sel1.eq(0)]
            m_ = Signal(self._acc_shape, name=f"m{li}")
            dp.d.sync += m_.eq(a * b)
            p = delay(dp, m_, 1, name=f"p{li}")
            sel2 = delay(dp, sel1, 2, name=f"sel2_{li}")
            for o in range(self._n_out):
                acc = Signal(self._acc_shape, name=f"acc{li}_{o}")
                with dp.If(v2):
                    term = p if self._n_out == 1 else Mux(sel2 == o, p, 0)
                    with dp.If(first2):
                        dp.d.sync += acc.eq(term)
                    with dp.Else():
                        dp.d.sync += acc.eq(acc + term)
                accs[o].append(acc)
        done3 = Signal()
        sof3, eol3 = Signal(), Signal()
        dp.d.sync += [done3.eq(v2 & last2), sof3.eq(sof2), eol3.eq(eol2)]

        levels = 0
        totals = []
        for o in range(self._n_out):
            tot, levels = sum_tree(dp, accs[o], name=f"tree{o}")
            totals.append(tot)
        # The rounding registered, then the saturation into the output register: the
        # rounding's carry chain and the limits' comparisons are separate paths.
        vt = delay(dp, done3, levels + 1, name="vt")
        soft, eolt = (delay(dp, sof3, levels + 1, name="soft"),
                      delay(dp, eol3, levels + 1, name="eolt"))

        dp.d.sync += [self.o.valid.eq(vt), self.o.payload.sof.eq(soft),
                      self.o.payload.eol.eq(eolt)]
        for o, tot in enumerate(totals):
            rounded = round_shift(tot, self._shift)
            r = Signal(rounded.shape(), name=f"round{o}")
            dp.d.sync += [r.eq(rounded), self.o.payload.data[o].eq(saturate(r, self._fmt))]

        m.submodules.datapath = EnableInserter(en)(dp)
        return m
