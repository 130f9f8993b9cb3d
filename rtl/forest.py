"""The forest stage: feature vectors of both channels in, flow codes out."""

from __future__ import annotations

from amaranth.hdl import Array, Cat, Const, Module, Mux, Signal, unsigned
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out
from amaranth.utils import ceil_log2

from tauflow.model.config import Config
from tauflow.model.fixed import average_terms
from tauflow.model.nodemem import QuantForest, node_word_bits

from .arith import round_shift, saturate, sum_shape
from .layouts import flow_layout, forest_in_layout, framed, shape_of
from .tree_engine import TreeEngine, node_depth, walk_cycles

__all__ = ["Forest", "forest_worst_case", "shift_add"]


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


def forest_worst_case(max_depth: int, walkers: int = 1, lanes: int = 1):
    """Steady-state cycles per pixel and latency when every walk is ``max_depth`` deep:
    ``((T + 1) / lanes, T + 2)`` with ``T = 2 walk_cycles(max_depth)`` (one walker) or
    ``walk_cycles(max_depth)`` (two; :func:`~tauflow.rtl.tree_engine.walk_cycles`).  The
    latency bounds every pixel's (no output stall)."""
    t = walk_cycles(max_depth) * (2 if walkers == 1 else 1)
    return (t + 1) / lanes, t + 2


class Forest(wiring.Component):
    """Regression forest of the TTC core: ``vx``, ``vy`` from the two channels' features.

    ``lanes`` pixels in flight, each in its own lane; every lane has its walkers in every
    tree's :class:`~tauflow.rtl.tree_engine.TreeEngine` (one engine per tree, all in
    parallel; the x and y features share the trees).  ``walkers=1``: the lane's engines
    walk the x features, then the y features.  ``walkers=2``: they walk both at once
    (twice the throughput, twice the feature multiplexers).  Each engine thus runs
    ``walkers * lanes`` walkers, two on each copy of its node memory (one true dual-port
    block RAM per copy: ``ceil(walkers * lanes / 2)`` copies).  Pixels are dealt to the
    lanes round robin (an input beat waits for its lane) and their results collected
    round robin, so the output is in input order, one beat per input beat, framing
    passed through.  The leaf values of each channel of a lane are summed (adder tree,
    exact) into the lane's result register; the output register multiplies the sums by
    ``1 / n_trees`` as the shift-add constant of :func:`tauflow.model.fixed.average_terms`
    (rounding half up once) and saturates them to ``cfg.fx.flow``, exactly as
    :meth:`tauflow.model.fixed.FixedModel.speed_codes`.

    Double buffering (``banks=2``): every node memory holds two banks, each pixel walks
    the bank ``bank`` gave at its input transfer (carried with it through its lane), and
    the write port writes any bank while pixels walk the other, without delaying them.
    A host loads a new forest into the bank no pixel uses and switches ``bank`` at the
    pixel the forest is to start with (a frame's first): pixels before it keep the old
    forest, pixels from it on use the new one, in every lane.

    Timing (cycles; ``dx``, ``dy``: the most split nodes any tree visits for the pixel's
    x, y features; a lane walks ``T = (2 dx + 3) + (2 dy + 3)`` cycles with one walker,
    ``2 max(dx, dy) + 3`` with two: :func:`~tauflow.rtl.tree_engine.walk_cycles`): with
    one lane a pixel is accepted when the stage
    is idle, the next one ``T + 1`` cycles later, and its output is valid ``T + 2`` cycles
    after the input transfer when ``o`` does not stall; the tests' ``forest_cycles``
    (``tests/helpers.py``) gives the exact schedule for any number of lanes.  Worst
    case (``dx = dy = max_depth``): ``(T + 1) / lanes`` cycles per pixel, latency
    ``T + 2`` (:func:`forest_worst_case`): for the default depth 11, one walker and
    one lane 51 and 52, two walkers 26 and 27, two walkers and three lanes 8.67 and 27.

    Parameters
    ----------
    cfg : Config
        Formats, ``n_trees``, ``n_inputs``, ``max_splits`` (memory depth,
        :func:`~tauflow.rtl.tree_engine.node_depth`).
    qforest : QuantForest
        The trees loaded at configuration (memory init); ``n_trees`` of them.
    walkers : 1 or 2
        Walks per pixel and tree in parallel (build-time).
    lanes : int
        Pixels in flight (build-time); each lane adds ``walkers`` walkers to every
        engine and a result register.
    banks : 1 or 2
        Banks of every node memory (build-time): with 2 a new forest is written into
        one bank while pixels walk the other, and ``bank`` picks per pixel which one
        they walk.  ``qforest`` is in both at configuration.  Twice the node memory.

    Members
    -------
    i : In(stream.Signature(forest_in_layout(cfg)))
        ``feat_x``, ``feat_y``: ``cfg.n_inputs`` feature codes of each channel
        (``cfg.fx.feature``, signed Q17.6 by default); ``ok_x``, ``ok_y``, ``sof``,
        ``eol`` passed through.
    o : Out(stream.Signature(flow_layout(cfg)))
        ``vx``, ``vy``: flow codes (``cfg.fx.flow``, signed Q4.5 pixels/frame by
        default); the bits passed through.
    bank : In(1)
        Node memory bank of the pixel transferred on ``i`` in this cycle (sampled with
        the payload, at the input transfer): the pixel walks that bank in every tree,
        whatever ``bank`` does later (ignored with ``banks=1``).
    wr_tree, wr_addr, wr_bank, wr_data, wr_en : In
        Node memory write port: when ``wr_en``, word ``wr_data`` (``node_word_bits``)
        is written at ``wr_addr`` of bank ``wr_bank`` (ignored with ``banks=1``) of
        every copy of tree ``wr_tree``.  The inputs are registered: the word is in the
        memory 2 cycles after the ``wr_en`` cycle (3 if a walk was fetching on the
        port), so a pixel transferred 3 cycles or more after the last ``wr_en`` sees it.
        ``wr_en`` at most every other cycle while pixels are in flight (the AXI4-Lite
        register block writes at most one word per 2 cycles).  Write a bank only while
        no pixel in flight walks it (``bank_busy``), else those pixels see a mix of
        trees; with ``banks=1``: only while the stage is idle.  Writes never delay or
        disturb the walks of the other bank.
    bank_busy : Out(2)
        Bit ``b``: a pixel walking bank ``b`` is in a lane (from the cycle after its
        input transfer until its sums have left the engines).
    overrun : Out(1)
        Sticky (cleared by reset): some walk was cut by the level bound (a corrupt
        tree: more than ``cfg.max_depth`` splits on a path, e.g. a child address loop
        or one pointing past the tree); that tree's leaf value was taken as 0
        (:class:`~tauflow.rtl.tree_engine.TreeEngine`).  The stream goes on, one output
        beat per input beat, each walk at most ``walk_cycles(cfg.max_depth)`` cycles.
    """

    def __init__(self, cfg: Config, qforest: QuantForest, *, walkers: int = 1,
                 lanes: int = 1, banks: int = 1):
        if qforest.n_trees != cfg.n_trees:
            raise ValueError(f"{qforest.n_trees} trees given, the configuration has "
                             f"{cfg.n_trees}")
        if walkers not in (1, 2):
            raise ValueError("walkers must be 1 or 2")
        if lanes < 1:
            raise ValueError("lanes must be at least 1")
        if banks not in (1, 2):
            raise ValueError("banks must be 1 or 2")
        self._banks = banks
        self._cfg = cfg
        self._walkers = walkers
        self._lanes = lanes
        self._words = qforest.words()
        self._depth = node_depth(cfg)
        super().__init__({
            "i": In(stream.Signature(forest_in_layout(cfg))),
            "o": Out(stream.Signature(flow_layout(cfg))),
            "bank": In(1),
            "wr_tree": In(unsigned(max(1, ceil_log2(cfg.n_trees)))),
            "wr_addr": In(unsigned(ceil_log2(self._depth))),
            "wr_bank": In(1),
            "wr_data": In(unsigned(node_word_bits(cfg))),
            "wr_en": In(1),
            "bank_busy": Out(2),
            "overrun": Out(1),
        })

    @staticmethod
    def memory_bits(cfg: Config, *, walkers: int = 1, lanes: int = 1, banks: int = 1) -> int:
        """Node memory bits of the stage: every bank of every copy of every tree."""
        return cfg.n_trees * TreeEngine.memory_bits(cfg, walkers * lanes, banks)

    def elaborate(self, platform):
        cfg = self._cfg
        fx = cfg.fx
        m = Module()
        nw, nl = self._walkers, self._lanes
        dual = nw == 2
        engines = []
        # The write port registered: the engines want its inputs held a second cycle.
        wq_tree = Signal.like(self.wr_tree, name="wq_tree")
        wq_addr = Signal.like(self.wr_addr, name="wq_addr")
        wq_data = Signal.like(self.wr_data, name="wq_data")
        wq_bank, wq_en = Signal(name="wq_bank"), Signal(name="wq_en")
        m.d.sync += wq_en.eq(self.wr_en)
        with m.If(self.wr_en):
            m.d.sync += [wq_tree.eq(self.wr_tree), wq_addr.eq(self.wr_addr),
                         wq_bank.eq(self.wr_bank), wq_data.eq(self.wr_data)]
        for k, words in enumerate(self._words):
            e = TreeEngine(cfg, words=words, walkers=nw * nl, banks=self._banks)
            m.submodules[f"engine_{k}"] = e
            engines.append(e)
            m.d.comb += [e.wr_addr.eq(wq_addr), e.wr_bank.eq(wq_bank), e.wr_data.eq(wq_data),
                         e.wr_en.eq(wq_en & (wq_tree == k))]
        m.d.comb += self.overrun.eq(Cat(e.overrun for e in engines).any())

        sshape = sum_shape(shape_of(fx.leaf), cfg.n_trees)
        side = framed({"ok_x": 1, "ok_y": 1})
        in_lane = Signal(range(nl)) if nl > 1 else Const(0)
        out_lane = Signal(range(nl)) if nl > 1 else Const(0)
        move_o = ~self.o.valid | self.o.ready
        idle, in_use, r_valid, r_x, r_y, r_side = [], [], [], [], [], []
        for lane in range(nl):
            sfx = "" if nl == 1 else f"_{lane}"
            walkers = [lane * nw + w for w in range(nw)]
            inp = Signal(forest_in_layout(cfg), name=f"inp{sfx}")
            lbank = Signal(name=f"bank{sfx}")
            start = Signal(name=f"start{sfx}")
            lane_idle = Signal(name=f"idle{sfx}")
            if dual:
                chan = None
                feats = [inp.feat_x, inp.feat_y]
            else:
                chan = Signal(name=f"chan{sfx}")      # 0: x phase, 1: y phase
                feats = [Mux(chan, inp.feat_y.as_value(), inp.feat_x.as_value())]
            # A start in IDLE is the input transfer: the bank comes with the payload.
            wbank = Mux(lane_idle, self.bank, lbank)
            for e in engines:
                for w, j in enumerate(walkers):
                    m.d.comb += [e.features[j].eq(feats[w]), e.start[j].eq(start),
                                 e.bank[j].eq(wbank)]
            busy = Cat(e.busy[j] for e in engines for j in walkers).any()
            sums = []
            for w, j in enumerate(walkers):
                t = Signal(sshape, name=f"tree_sum{sfx}_{w}")
                m.d.comb += t.eq(_adder_tree([e.leaf[j] for e in engines]))
                sums.append(t)
            sum_x = None if dual else Signal(sshape, name=f"sum_x{sfx}")

            # Result register: the lane's two sums and bits, until the output takes them.
            rv = Signal(name=f"r_valid{sfx}")
            rx = Signal(sshape, name=f"r_x{sfx}")
            ry = Signal(sshape, name=f"r_y{sfx}")
            rs = Signal(side, name=f"r_side{sfx}")
            collect = move_o & rv & (out_lane == lane)
            load = Signal(name=f"load{sfx}")
            accept = self.i.valid & lane_idle & (in_lane == lane)

            with m.FSM(name=f"lane{sfx}"):
                with m.State("IDLE"):
                    m.d.comb += lane_idle.eq(1)
                    with m.If(accept):
                        m.d.sync += [inp.eq(self.i.payload), lbank.eq(self.bank)]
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
                    with m.If(~busy & (~rv | collect)):
                        m.d.comb += load.eq(1)
                        m.next = "IDLE"

            sx, sy = (sums[0], sums[1]) if dual else (sum_x, sums[0])
            with m.If(load):
                m.d.sync += [rv.eq(1), rx.eq(sx), ry.eq(sy),
                             rs.ok_x.eq(inp.ok_x), rs.ok_y.eq(inp.ok_y),
                             rs.sof.eq(inp.sof), rs.eol.eq(inp.eol)]
            with m.Elif(collect):
                m.d.sync += rv.eq(0)
            idle.append(lane_idle)
            in_use.append(~lane_idle & (lbank == 0))
            in_use.append(~lane_idle & (lbank == 1))
            r_valid.append(rv)
            r_x.append(rx)
            r_y.append(ry)
            r_side.append(rs)

        m.d.comb += [self.i.ready.eq(Array(idle)[in_lane]),
                     self.bank_busy.eq(Cat(Cat(in_use[0::2]).any(), Cat(in_use[1::2]).any()))]
        sel_valid = Signal()
        sel_x, sel_y = Signal(sshape), Signal(sshape)
        sel_side = Signal(side)
        m.d.comb += [sel_valid.eq(Array(r_valid)[out_lane]), sel_x.eq(Array(r_x)[out_lane]),
                     sel_y.eq(Array(r_y)[out_lane]), sel_side.eq(Array(r_side)[out_lane])]
        if nl > 1:
            with m.If(self.i.valid & self.i.ready):
                m.d.sync += in_lane.eq(Mux(in_lane == nl - 1, 0, in_lane + 1))
            with m.If(move_o & sel_valid):
                m.d.sync += out_lane.eq(Mux(out_lane == nl - 1, 0, out_lane + 1))

        terms = average_terms(cfg)
        with m.If(move_o):
            m.d.sync += self.o.valid.eq(sel_valid)
            with m.If(sel_valid):
                m.d.sync += [
                    self.o.payload.vx.eq(saturate(shift_add(sel_x, terms), fx.flow)),
                    self.o.payload.vy.eq(saturate(shift_add(sel_y, terms), fx.flow)),
                    self.o.payload.ok_x.eq(sel_side.ok_x), self.o.payload.ok_y.eq(sel_side.ok_y),
                    self.o.payload.sof.eq(sel_side.sof), self.o.payload.eol.eq(sel_side.eol),
                ]
        return m
