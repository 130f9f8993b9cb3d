"""The forest stage: feature vectors of both channels in, flow codes out."""

from __future__ import annotations

from amaranth.hdl import Cat, Module, Mux, Signal, unsigned
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out
from amaranth.utils import ceil_log2

from tauflow.model.config import Config
from tauflow.model.fixed import average_terms
from tauflow.model.nodemem import QuantForest, node_word_bits

from .arith import round_shift, saturate, sum_shape
from .layouts import flow_layout, forest_in_layout, framed, shape_of
from .tree_engine import TreeEngine, node_depth

__all__ = ["Forest", "forest_cycles", "shift_add"]


def shift_add(value, terms):
    """``value`` times ``sum(sign * 2**-shift)`` as :func:`tauflow.model.fixedpoint.shift_add`:
    the terms ``sign * (value << (G - shift))`` summed exactly, then one rounding (half
    up) by ``G``, the largest shift."""
    g = max(s for _, s in terms)
    acc = 0
    for sign, s in terms:
        t = value << (g - s)
        acc = acc + t if sign > 0 else acc - t
    return round_shift(acc, g)


def _adder_tree(values):
    level = list(values)
    while len(level) > 1:
        level = [level[k] + level[k + 1] if k + 1 < len(level) else level[k]
                 for k in range(0, len(level), 2)]
    return level[0]


def forest_cycles(depth_x, depth_y, walkers: int = 1):
    """Cycles the stage spends on one pixel, and its latency, given the split nodes each
    tree visits for the pixel's x and y features (arrays ``(n_trees, ...)``, as
    ``QuantForest.traverse`` returns): ``(interval, latency)``.

    One walker per tree: ``T = Tx + Ty`` with ``Tx = 2 * (max over trees of depth_x +
    1)`` (the slowest walk of the x phase) and ``Ty`` likewise; two walkers:
    ``T = 2 * (max over trees and channels + 1)``.  The next pixel is accepted
    ``T + 1`` cycles after this one; its output is valid ``T + 2`` cycles after its
    input transfer (no output stall).
    """
    import numpy as np
    dx, dy = np.max(depth_x, axis=0), np.max(depth_y, axis=0)
    t = 2 * (dx + 1) + 2 * (dy + 1) if walkers == 1 else 2 * (np.maximum(dx, dy) + 1)
    return t + 1, t + 2


class Forest(wiring.Component):
    """Regression forest of the TTC core: ``vx``, ``vy`` from the two channels' features.

    One :class:`~tauflow.rtl.tree_engine.TreeEngine` per tree, all in parallel; the x and
    y features share the trees.  ``walkers=1``: all engines walk the x features, then
    all walk the y features.  ``walkers=2``: each engine walks both at once, one on each
    port of its node memory (twice the throughput, the same memory, twice the feature
    multiplexers).  The leaf values of each channel are summed (adder tree, exact), multiplied
    by ``1 / n_trees`` as the shift-add constant of
    :func:`tauflow.model.fixed.average_terms` (rounding half up once) and saturated to
    ``cfg.fx.flow``, exactly as :meth:`tauflow.model.fixed.FixedModel.speed_codes`.

    Timing (cycles; ``dx``, ``dy``: the most split nodes any tree visits for the pixel's
    x, y features; ``T = 2 (dx + 1) + 2 (dy + 1)`` with one walker, ``2 (max(dx, dy) +
    1)`` with two): a pixel is accepted when the stage is idle, the next one ``T + 1``
    cycles later; its output is valid ``T + 2`` cycles after the input transfer when
    ``o`` does not stall.  Worst case (``dx = dy = max_depth``), one walker: ``4
    max_depth + 5`` cycles per pixel, latency ``4 max_depth + 6`` (49 and 50 for the
    default depth 11); two walkers: ``2 max_depth + 3`` and ``2 max_depth + 4`` (25 and
    26).  :func:`forest_cycles` gives both per pixel.

    Parameters
    ----------
    cfg : Config
        Formats, ``n_trees``, ``n_inputs``, ``max_splits`` (memory depth,
        :func:`~tauflow.rtl.tree_engine.node_depth`).
    qforest : QuantForest
        The trees loaded at configuration (memory init); ``n_trees`` of them.
    walkers : 1 or 2
        Walks per tree in parallel (build-time).

    Members
    -------
    i : In(stream.Signature(forest_in_layout(cfg)))
        ``feat_x``, ``feat_y``: ``cfg.n_inputs`` feature codes of each channel
        (``cfg.fx.feature``, signed Q17.6 by default); ``ok_x``, ``ok_y``, ``sof``,
        ``eol`` passed through.
    o : Out(stream.Signature(flow_layout(cfg)))
        ``vx``, ``vy``: flow codes (``cfg.fx.flow``, signed Q4.7 pixels/frame by
        default); the bits passed through.
    wr_tree, wr_addr, wr_data, wr_en : In
        Node memory write port: when ``wr_en``, word ``wr_data`` (``node_word_bits``)
        is written at ``wr_addr`` of tree ``wr_tree``.  Write only while the stage is
        idle (no beat in flight), else the pixels in flight see a mix of trees.
    """

    def __init__(self, cfg: Config, qforest: QuantForest, *, walkers: int = 1):
        if qforest.n_trees != cfg.n_trees:
            raise ValueError(f"{qforest.n_trees} trees given, the configuration has "
                             f"{cfg.n_trees}")
        if walkers not in (1, 2):
            raise ValueError("walkers must be 1 or 2")
        self._cfg = cfg
        self._walkers = walkers
        self._words = qforest.words()
        self._depth = node_depth(cfg)
        super().__init__({
            "i": In(stream.Signature(forest_in_layout(cfg))),
            "o": Out(stream.Signature(flow_layout(cfg))),
            "wr_tree": In(unsigned(max(1, ceil_log2(cfg.n_trees)))),
            "wr_addr": In(unsigned(ceil_log2(self._depth))),
            "wr_data": In(unsigned(node_word_bits(cfg))),
            "wr_en": In(1),
        })

    def elaborate(self, platform):
        cfg = self._cfg
        fx = cfg.fx
        m = Module()
        dual = self._walkers == 2
        engines = []
        for k, words in enumerate(self._words):
            e = TreeEngine(cfg, words=words, walkers=self._walkers)
            m.submodules[f"engine_{k}"] = e
            engines.append(e)

        inp = Signal(forest_in_layout(cfg))
        start = Signal()
        if dual:
            chan = None
            feats = [inp.feat_x, inp.feat_y]
        else:
            chan = Signal()                    # 0: x phase, 1: y phase
            feats = [Mux(chan, inp.feat_y.as_value(), inp.feat_x.as_value())]
        for k, e in enumerate(engines):
            for w in range(self._walkers):
                m.d.comb += [e.features[w].eq(feats[w]), e.start[w].eq(start)]
            m.d.comb += [e.wr_addr.eq(self.wr_addr), e.wr_data.eq(self.wr_data),
                         e.wr_en.eq(self.wr_en & (self.wr_tree == k))]
        busy = Cat(b for e in engines for b in e.busy).any()

        sshape = sum_shape(shape_of(fx.leaf), cfg.n_trees)
        sums = []
        for w in range(self._walkers):
            t = Signal(sshape, name=f"tree_sum_{w}")
            m.d.comb += t.eq(_adder_tree([e.leaf[w] for e in engines]))
            sums.append(t)
        sum_x = None if dual else Signal(sshape)

        # Averaging pipeline: s1 (the two sums) -> o (shift-add, round, saturate).
        s1_valid = Signal()
        s1_x = Signal(sshape)
        s1_y = Signal(sshape)
        s1_side = Signal(framed({"ok_x": 1, "ok_y": 1}))
        move_o = ~self.o.valid | self.o.ready
        s1_free = ~s1_valid | move_o
        load_s1 = Signal()

        with m.FSM():
            with m.State("IDLE"):
                m.d.comb += self.i.ready.eq(1)
                with m.If(self.i.valid):
                    m.d.sync += inp.eq(self.i.payload)
                    if not dual:
                        m.d.sync += chan.eq(0)
                    m.d.comb += start.eq(1)
                    m.next = "Y" if dual else "X"
            if not dual:
                with m.State("X"):
                    with m.If(~busy):
                        m.d.sync += [sum_x.eq(sums[0]), chan.eq(1)]
                        m.d.comb += start.eq(1)
                        m.next = "Y"
            with m.State("Y"):
                with m.If(~busy & s1_free):
                    m.d.comb += load_s1.eq(1)
                    m.next = "IDLE"

        sx, sy = (sums[0], sums[1]) if dual else (sum_x, sums[0])
        with m.If(load_s1):
            m.d.sync += [s1_valid.eq(1), s1_x.eq(sx), s1_y.eq(sy),
                         s1_side.ok_x.eq(inp.ok_x), s1_side.ok_y.eq(inp.ok_y),
                         s1_side.sof.eq(inp.sof), s1_side.eol.eq(inp.eol)]
        with m.Elif(move_o):
            m.d.sync += s1_valid.eq(0)

        terms = average_terms(cfg)
        with m.If(move_o):
            m.d.sync += self.o.valid.eq(s1_valid)
            with m.If(s1_valid):
                m.d.sync += [
                    self.o.payload.vx.eq(saturate(shift_add(s1_x, terms), fx.flow)),
                    self.o.payload.vy.eq(saturate(shift_add(s1_y, terms), fx.flow)),
                    self.o.payload.ok_x.eq(s1_side.ok_x), self.o.payload.ok_y.eq(s1_side.ok_y),
                    self.o.payload.sof.eq(s1_side.sof), self.o.payload.eol.eq(s1_side.eol),
                ]
        return m
