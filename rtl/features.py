"""Forest features from the energies: the fourth stage of the core."""

from __future__ import annotations

import math

from amaranth.hdl import Cat, Const, EnableInserter, Module, Mux, Signal, unsigned
from amaranth.lib import stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from tauflow.model import fixed
from tauflow.model.config import Config
from tauflow.model.fixedpoint import log2_table

from .arith import delay, saturate, sum_shape, sum_tree
from .layouts import energy_layout, forest_in_layout, shape_of

__all__ = ["Features", "features_plan", "leading_one"]

#: Cycles of a log unit, from its operand's register to the log's.
_LOG_CYCLES = 4


def leading_one(x):
    """``(any, position)`` of the highest set bit of ``x``: a balanced tree of
    multiplexers (``ceil(log2(width))`` levels); position 0 when ``x`` is 0 or 1."""
    w = len(x)
    size = 1 << max(1, math.ceil(math.log2(w)))
    bits = Cat(x, Const(0, size - w)) if size > w else x

    def tree(v):
        if len(v) == 2:
            return v[0] | v[1], v[1]
        half = len(v) // 2
        lo_any, lo_pos = tree(v[:half])
        hi_any, hi_pos = tree(v[half:])
        return lo_any | hi_any, Cat(Mux(hi_any, hi_pos, lo_pos), hi_any)
    return tree(bits)


def features_plan(cfg: Config, cycles: int):
    """``(cycles, lanes)``: the ``2 n_features`` energies ``(channel, feature)`` of a
    pixel dealt in order to ``ceil(2 n_features / cycles)`` log units, consecutive
    ones each; at least ``levels + 2`` cycles (``levels`` of the adder tree joining the
    units' partial channel totals), the time the bank of logs is held."""
    items = [(ch, e) for ch in range(2) for e in range(cfg.n_features)]
    n = max(1, math.ceil(len(items) / max(1, cycles)))
    per = math.ceil(len(items) / n)
    lanes = [items[k:k + per] for k in range(0, len(items), per)]
    levels = math.ceil(math.log2(max(1, len(lanes))))
    return max(per, levels + 2), lanes


class Features(wiring.Component):
    """Forest inputs of both channels from their energies, bit for bit
    :func:`tauflow.model.fixed.features` and :meth:`~tauflow.model.fixed.FixedModel.inputs`.

    Per channel: the total ``sum E`` (exact, ``energy_sum_format``), the energy-valid bit
    ``total >= fixed.energy_threshold_code(cfg)``, and ``n_inputs`` feature words: with
    ``feature == "normalized"`` ``L(E) - L(total)``, with ``"raw"`` ``E >> raw_shift``;
    with ``opponent`` then ``L(E(+fT)) - L(E(-fT))`` for ``fT > 0``; each saturated to
    ``cfg.fx.feature``; with ``cross_channel`` the other channel's words appended.
    ``L`` is :func:`~tauflow.model.fixedpoint.log2_fixed`: a leading-one detector (a
    multiplexer tree), the ``log_mantissa`` bits below the leading one (a barrel
    shifter) looking up a ROM of ``2**log_mantissa`` entries
    (:func:`~tauflow.model.fixedpoint.log2_table`; a
    :class:`~amaranth.lib.memory.Memory` read port of latency 1), plus
    ``position << log_frac``.

    The ``2 n_features`` energies are dealt to ``lanes`` log units
    (:func:`features_plan`), each taking one energy per cycle from the input beat (held
    on ``i`` for :attr:`cycles` cycles) and summing its energies of each channel; the
    units' partial totals meet in a registered adder tree, whose result goes through a
    log unit of its own per channel.  The logs of a pixel are held in a bank while that
    happens; the differences and saturations go into the output register.

    Cycles per pixel: :attr:`cycles` = ``max(ceil(2 n_features / lanes), levels + 2)``,
    :attr:`lanes` the fewest units that reach the ``cycles`` asked for
    (:func:`features_plan`; ``cycles=1``: one unit per energy).  The whole datapath holds
    while the output beat waits.

    Memory: one ROM of ``2**cfg.fx.log_mantissa`` words of ``cfg.fx.log_frac`` bits per
    log unit, ``lanes + 2`` units: ``(lanes + 2) * 2**log_mantissa * log_frac`` bits.

    Parameters
    ----------
    cfg : Config
    cycles : int
        Cycles per pixel wanted (sets the number of log units).

    Attributes
    ----------
    i : In(stream.Signature(energy_layout(cfg)))
        Energies ``ex``, ``ey`` (``energy_format``, unsigned Q16.20), framing.
    o : Out(stream.Signature(forest_in_layout(cfg)))
        ``feat_x`` (``inputs(ex, ey)``), ``feat_y`` (``inputs(ey, ex)``) in
        ``cfg.fx.feature`` (signed Q17.6 by default), ``ok_x``, ``ok_y`` (the energy-valid bits),
        the input's ``sof`` / ``eol``.  Latency: :attr:`latency` cycles from the input
        transfer to ``o.valid``.
    threshold : In(energy_sum_format(cfg)), init ``fixed.energy_threshold_code(cfg)``
        Energy threshold (unsigned, the totals' format): ``ok`` is ``total >= threshold``,
        with the value the port has in the cycle the pixel is taken (a run-time setting;
        the core changes it only at a frame's first pixel).
    """

    def __init__(self, *, cfg: Config, cycles: int = 60):
        self._cfg = cfg
        self._cycles, self._lanes = features_plan(cfg, cycles)
        super().__init__({
            "i": In(stream.Signature(energy_layout(cfg))),
            "o": Out(stream.Signature(forest_in_layout(cfg))),
            "threshold": In(self.threshold_shape(cfg), init=fixed.energy_threshold_code(cfg)),
        })

    @staticmethod
    def threshold_shape(cfg: Config):
        """Shape of the energy threshold: :func:`~tauflow.model.fixed.energy_sum_format`."""
        return shape_of(fixed.energy_sum_format(cfg))

    @property
    def cycles(self) -> int:
        """Cycles per pixel."""
        return self._cycles

    @property
    def lanes(self) -> int:
        """Log units (besides the two of the totals)."""
        return len(self._lanes)

    @property
    def levels(self) -> int:
        return math.ceil(math.log2(max(1, len(self._lanes))))

    @property
    def latency(self) -> int:
        """Cycles from the input transfer (the beat's last cycle on ``i``) to ``o.valid``."""
        return self.levels + _LOG_CYCLES + 5

    def elaborate(self, platform):
        m = Module()
        dp = Module()
        cfg, fx = self._cfg, self._cfg.fx
        nf, cyc, lanes = cfg.n_features, self._cycles, self._lanes
        k_m, frac = fx.log_mantissa, fx.log_frac
        e_fmt = fixed.energy_format(cfg)
        t_shape = sum_shape(shape_of(e_fmt), nf)
        use_log = cfg.feature == "normalized" or cfg.opponent
        raw = cfg.feature == "raw"
        table = [int(v) for v in log2_table(k_m, frac)]
        log_shape = unsigned((t_shape.width << frac).bit_length())

        en = Signal()
        m.d.comb += en.eq(~self.o.valid | self.o.ready)

        slot = Signal(range(cyc), name="slot") if cyc > 1 else Const(0, 1)
        last = slot == cyc - 1
        if cyc > 1:
            with dp.If(self.i.valid):
                dp.d.sync += slot.eq(Mux(last, 0, slot + 1))
        m.d.comb += self.i.ready.eq(en & last)
        done = Signal()
        m.d.comb += done.eq(self.i.valid & last)
        srcs = (self.i.payload.ex, self.i.payload.ey)

        def log_unit(x, name):
            """Registered log2_fixed of ``x`` (valid :data:`_LOG_CYCLES` = 4 cycles after
            ``x``): the leading one, the mantissa shifted up (registered apart, so the
            shifter and the table's address logic are separate paths), the table, the
            sum."""
            w = len(x)
            _, pos = leading_one(x)
            p2 = Signal(range(w), name=f"{name}_p")
            sh2 = Signal(range(w), name=f"{name}_sh")
            x2 = Signal(len(x), name=f"{name}_x")
            dp.d.sync += [p2.eq(pos), sh2.eq(w - 1 - pos), x2.eq(x)]
            norm = Signal(k_m, name=f"{name}_norm")
            dp.d.sync += norm.eq((x2 << sh2)[w - 1 - k_m:w - 1])
            rom = Memory(shape=unsigned(max(table).bit_length()), depth=len(table),
                         init=table)
            m.submodules[f"{name}_rom"] = rom
            rd = rom.read_port()
            m.d.comb += [rd.addr.eq(norm), rd.en.eq(en)]
            p4 = delay(dp, p2, 2, name=f"{name}_p4")
            lg = Signal(log_shape, name=f"{name}_log")
            dp.d.sync += lg.eq((p4 << frac) + rd.data)
            return lg

        # Log units: slot t takes its energy; its log is written 5 cycles later.
        n_items = 2 * nf
        logs = [Signal(log_shape, name=f"L{k}") for k in range(n_items)] if use_log else []
        raws = [Signal(shape_of(fx.feature), name=f"R{k}") for k in range(n_items)] if raw \
            else []
        partial = [[], []]
        for li, lane in enumerate(lanes):
            x1 = Signal(shape_of(e_fmt), name=f"x1_{li}")
            v1 = Signal(name=f"v1_{li}")
            k1 = Signal(range(max(len(lane), 2)), name=f"k1_{li}")
            ch1 = Signal(name=f"ch1_{li}")
            first1 = Signal(name=f"first1_{li}")
            dp.d.sync += v1.eq(0)
            with dp.If(self.i.valid):
                with dp.Switch(slot):
                    for k, (ch, e) in enumerate(lane):
                        with dp.Case(k):
                            dp.d.sync += [x1.eq(srcs[ch][e]), v1.eq(1), k1.eq(k),
                                          ch1.eq(ch),
                                          first1.eq(k == 0 or lane[k - 1][0] != ch)]
            for ch in sorted({c for c, _ in lane}):
                tot = Signal(t_shape, name=f"tot{li}_{ch}")
                with dp.If(v1 & (ch1 == ch)):
                    dp.d.sync += tot.eq(Mux(first1, 0, tot) + x1)
                partial[ch].append(tot)
            v4 = delay(dp, v1, _LOG_CYCLES, name=f"v4_{li}")
            k4 = delay(dp, k1, _LOG_CYCLES, name=f"k4_{li}")
            if use_log:
                lg = log_unit(x1, f"lu{li}")
                with dp.If(v4):
                    with dp.Switch(k4):
                        for k, (ch, e) in enumerate(lane):
                            with dp.Case(k):
                                dp.d.sync += logs[ch * nf + e].eq(lg)
            if raw:
                r3 = Signal(shape_of(fx.feature), name=f"r3_{li}")
                x2 = delay(dp, x1, 1, name=f"xr2_{li}")
                dp.d.sync += r3.eq(saturate(x2 >> fx.raw_shift, fx.feature))
                r4 = delay(dp, r3, _LOG_CYCLES - 2, name=f"r4_{li}")
                with dp.If(v4):
                    with dp.Switch(k4):
                        for k, (ch, e) in enumerate(lane):
                            with dp.Case(k):
                                dp.d.sync += raws[ch * nf + e].eq(r4)

        # The bank: all logs of the pixel are in place 6 cycles after its last slot.
        cap = delay(dp, done, _LOG_CYCLES + 2, name="cap")
        bank = []
        for k, s in enumerate(logs + raws):
            b = Signal(s.shape(), name=f"bank_{s.name}")
            with dp.If(cap):
                dp.d.sync += b.eq(s)
            bank.append(b)
        lb, rb = bank[:len(logs)], bank[len(logs):]

        # Totals: partial sums complete 2 cycles after the last slot.
        levels = self.levels
        # The threshold of each pixel is the port's value when the pixel is taken, carried
        # alongside its totals (taken in cycle t, partial sums complete in t + 2, the
        # totals in t + 3 + levels), so a change never splits a pixel.
        thr1 = Signal.like(self.threshold, name="thr1")
        with dp.If(done):
            dp.d.sync += thr1.eq(self.threshold)
        thr = delay(dp, thr1, levels + 2, name="thr")
        ltot, oks = [], []
        for ch in range(2):
            tot, lv = sum_tree(dp, partial[ch], name=f"total{ch}")
            tot = delay(dp, tot, levels - lv + 1, name=f"total{ch}_r")
            ok = Signal(name=f"ok{ch}")
            dp.d.sync += ok.eq(tot >= thr)
            oks.append(delay(dp, ok, _LOG_CYCLES, name=f"ok{ch}_d"))
            if use_log:
                ltot.append(log_unit(tot, f"lt{ch}"))

        # The words (differences of logs) are registered, then saturated into the output
        # register: two stages, so no subtraction and saturation share a path.
        diff = delay(dp, done, levels + _LOG_CYCLES + 3, name="diff")
        fin = delay(dp, diff, 1, name="fin")
        meta = [delay(dp, s, levels + _LOG_CYCLES + 4, name=n)
                for s, n in ((self.i.payload.sof, "sof"), (self.i.payload.eol, "eol"))]
        c, nfs = cfg.ft_count, len(cfg.fs)
        own = []
        for ch in range(2):
            words = []
            for e in range(nf):
                if raw:
                    words.append(rb[ch * nf + e])
                else:
                    words.append(lb[ch * nf + e] - ltot[ch])
            if cfg.opponent:
                for f in range(1, c + 1):
                    for s in range(nfs):
                        plus = lb[ch * nf + (c + f) * nfs + s]
                        minus = lb[ch * nf + (c - f) * nfs + s]
                        words.append(plus - minus)
            own.append(words)
        outs = ((self.o.payload.feat_x, own[0] + (own[1] if cfg.cross_channel else [])),
                (self.o.payload.feat_y, own[1] + (own[0] if cfg.cross_channel else [])))
        held = []
        for pi, (port, words) in enumerate(outs):
            regs = []
            for k, v in enumerate(words):
                r = Signal(v.shape(), name=f"w{pi}_{k}")
                with dp.If(diff):
                    dp.d.sync += r.eq(v)
                regs.append(r)
            held.append((port, regs))
        with dp.If(fin):
            for port, words in held:
                for k, v in enumerate(words):
                    dp.d.sync += port[k].eq(saturate(v, fx.feature))
            dp.d.sync += [self.o.payload.ok_x.eq(oks[0]), self.o.payload.ok_y.eq(oks[1]),
                          self.o.payload.sof.eq(meta[0]), self.o.payload.eol.eq(meta[1])]
        dp.d.sync += self.o.valid.eq(fin)

        m.submodules.datapath = EnableInserter(en)(dp)
        return m
