"""One tree of the forest: its node memory and the engine that walks it."""

from __future__ import annotations

from amaranth.hdl import Array, Cat, Const, Module, Mux, Signal, unsigned
from amaranth.lib import memory, wiring
from amaranth.lib.wiring import In, Out
from amaranth.utils import ceil_log2

from tauflow.model.config import Config
from tauflow.model.nodemem import memory_depth, node_word_bits

from .layouts import features_layout, node_layout, shape_of

__all__ = ["TreeEngine", "node_depth", "walk_cycles"]


def node_depth(cfg: Config) -> int:
    """Words of each node memory bank: :func:`tauflow.model.nodemem.memory_depth`."""
    return memory_depth(cfg)


def walk_cycles(depth):
    """Cycles of a walk that visits ``depth`` split nodes and a leaf: ``2 depth + 3``
    (the root's fetch and read register, then two cycles a level)."""
    return 2 * depth + 3


class TreeEngine(wiring.Component):
    """Walks one tree for one feature vector, two cycles per level; with ``walkers=n``
    ``n`` walks at once, two on each copy of the node memory.  Every read of the node
    memory is registered before it is used (the block RAM's output register).

    The node memory holds ``banks`` (1 or 2) banks of ``node_depth(cfg)`` words of
    ``node_word_bits(cfg)`` (the :mod:`tauflow.model.nodemem` format); the bank is the
    address MSB (``banks * node_depth(cfg)`` words), and every bank is initialised from
    ``words`` (the rest zero).  A walk reads one bank only, the one on ``bank[w]`` when it
    starts: with two banks, a new tree is written into one bank while walks read the
    other.  The memory is held in :meth:`copies_for` ``(walkers) = ceil(walkers / 2)``
    identical copies; each copy has one synchronous read port per walker it serves
    (walkers ``2c`` and ``2c + 1`` on copy ``c``; latency 1 cycle), its data registered
    (``node_q``, which nothing but the port feeds: the block RAM's ``DO_REG``), and one
    write port, and the write port writes every copy.

    The root's address goes to the read port with ``start`` (cycle 0); its word is in
    the register in cycle 2, the first compare cycle.  A compare cycle compares
    ``features[node.feature] <= node.threshold`` (signed) and puts the child's address
    (the next word, or ``node.right``) on the read port in the same cycle, so the child
    is compared two cycles later; a leaf ends the walk.  A walk that visits ``d`` split
    nodes and a leaf therefore takes exactly :func:`walk_cycles` ``(d) = 2d + 3``
    cycles: with ``start[w]`` high in cycle 0, ``busy[w]`` is high in cycles 1 ..
    2d+2 and ``leaf[w]`` holds the leaf value from cycle ``2d + 3`` on (``busy[w]``
    low).

    Level bound: a walk whose ``cfg.max_depth + 1``-th compare finds a split node (no
    valid tree is that deep; a corrupt one loaded at run time can loop) ends there, in
    ``walk_cycles(cfg.max_depth)`` cycles like the deepest valid walk, with leaf value 0,
    and sets the sticky :attr:`overrun`.  Child addresses are taken modulo
    ``node_depth(cfg)`` (their low ``ceil_log2(node_depth(cfg))`` bits) inside the walk's
    bank, so a walk never reads past its bank.  A feature index that is neither a leaf
    nor below ``cfg.n_inputs`` compares an unspecified feature code (the walk is still
    bounded).

    On a copy serving two walkers the write port shares its address with the second
    walker's read port, so the copy maps to one true dual-port block RAM (one read-only
    port, one read/write port).  The shared port writes in any cycle that walker does not
    fetch (a fetch: ``start``, or a compare cycle that goes on to a child); a write that
    arrives in one of its fetch cycles is performed in the next cycle (never a fetch
    cycle: a fetch is followed by a cycle that waits for the read register, and
    ``start`` comes only when the walker is not busy, after a compare that found a
    leaf), from the same ``wr_*`` inputs, which must therefore hold for that cycle too.
    Writes never delay or disturb a walk.

    Parameters
    ----------
    cfg : Config
        Formats (``cfg.fx``), ``n_inputs``, ``max_splits``, ``max_depth``.
    words : list of int
        Initial node words of the tree (``QuantForest.words()[k]``), in every bank.
    walkers : int
        Walks in parallel (at least 1); ``ceil(walkers / 2)`` copies of the memory.
    banks : 1 or 2
        Node memory banks (build-time).

    Members
    -------
    features : In(features_layout(cfg)).array(walkers)
        Feature codes of each walk (``cfg.fx.feature``, e.g. signed Q17.6), read in the
        compare cycles: hold them stable while ``busy``.
    start : In(1).array(walkers)
        Begin a walk at the root (node 0) in this cycle; only while ``busy`` is low
        (a start while busy restarts the walk, but may then meet a delayed write).
    bank : In(1).array(walkers)
        Bank of the walk, sampled with ``start`` (ignored with ``banks=1``).
    busy : Out(1).array(walkers)
        A walk is in progress.
    leaf : Out(cfg.fx.leaf).array(walkers)
        Leaf value of the last walk (signed, ``cfg.fx.leaf``, e.g. sQ6.5; 0 if cut by
        the level bound), valid while ``busy`` is low after a walk.
    overrun : Out(1)
        Sticky: a walk was cut by the level bound since reset.
    wr_addr, wr_bank, wr_data, wr_en : In
        Write port of the node memory, all copies: word ``wr_data`` at ``wr_addr`` of
        bank ``wr_bank`` (``wr_bank`` ignored with ``banks=1``), performed in the cycle
        of ``wr_en`` or the next (see above); ``wr_en`` at most every other cycle while
        walks are in progress, ``wr_*`` held the cycle after ``wr_en``.  Write a bank
        only while no walk reads it.
    """

    def __init__(self, cfg: Config, *, words=(), walkers: int = 1, banks: int = 1):
        if walkers < 1:
            raise ValueError("at least one walker")
        if banks not in (1, 2):
            raise ValueError("banks must be 1 or 2")
        self._cfg = cfg
        self._walkers = walkers
        self._banks = banks
        self._depth = node_depth(cfg)
        if len(words) > self._depth:
            raise ValueError(f"{len(words)} nodes do not fit a {self._depth}-word memory")
        self._words = list(words)
        super().__init__({
            "features": In(features_layout(cfg)).array(walkers),
            "start": In(1).array(walkers),
            "bank": In(1).array(walkers),
            "busy": Out(1).array(walkers),
            "leaf": Out(shape_of(cfg.fx.leaf)).array(walkers),
            "overrun": Out(1),
            "wr_addr": In(unsigned(ceil_log2(self._depth))),
            "wr_bank": In(1),
            "wr_data": In(unsigned(node_word_bits(cfg))),
            "wr_en": In(1),
        })

    @staticmethod
    def copies_for(walkers: int) -> int:
        """Copies of the node memory ``walkers`` walkers need: two ports each."""
        return (walkers + 1) // 2

    @staticmethod
    def memory_bits(cfg: Config, walkers: int = 1, banks: int = 1) -> int:
        """Node memory bits of one engine: every bank of every copy."""
        return TreeEngine.copies_for(walkers) * banks * node_depth(cfg) * node_word_bits(cfg)

    @property
    def depth(self) -> int:
        """Words of one bank."""
        return self._depth

    @property
    def banks(self) -> int:
        return self._banks

    @property
    def copies(self) -> int:
        return self.copies_for(self._walkers)

    def elaborate(self, platform):
        cfg = self._cfg
        m = Module()
        leaf_id = (1 << cfg.fx.node_feature_bits) - 1
        abits = ceil_log2(self._depth)
        two = self._banks == 2
        init = self._words + [0] * (self._depth - len(self._words)) if two else self._words
        waddr = Cat(self.wr_addr, self.wr_bank) if two else self.wr_addr
        cut_any = []
        for c in range(self.copies):
            mem = memory.Memory(shape=unsigned(node_word_bits(cfg)),
                                depth=self._banks * self._depth,
                                init=init * self._banks if two else init)
            m.submodules["mem" if self.copies == 1 else f"mem_{c}"] = mem
            wr = mem.write_port()
            m.d.comb += wr.data.eq(self.wr_data)
            ports = range(2 * c, min(2 * c + 2, self._walkers))
            for w in ports:
                rd = mem.read_port()
                start, busy, features = self.start[w], self.busy[w], self.features[w]
                # addr: this walk's bank (MSB) and node; level: compares done.
                addr = Signal(range(self._banks * self._depth), name=f"addr_{w}")
                level = Signal(range(cfg.max_depth + 1), name=f"level_{w}")
                compare = Signal(name=f"compare_{w}")      # node_q holds this level's node
                # The read data registered, fed by the port alone (DO_REG): loaded every
                # cycle, compared in the cycle after the one the port's data is for.
                node_q = Signal(unsigned(node_word_bits(cfg)), name=f"node_q_{w}")
                m.d.sync += node_q.eq(rd.data)
                node = node_layout(cfg)(node_q)
                # One case per feature (a parallel multiplexer, mapped to LUT6 and
                # MUXF7/F8 trees), not a shift of the whole vector by index * width.
                pick = Array(features[f] for f in range(cfg.n_inputs))[node.feature]
                go_left = pick <= node.threshold
                # Preorder: the left child is the next word (modulo the bank).
                child = Mux(go_left, addr[:abits] + 1, node.right)[:abits]
                child_addr = Cat(child, addr[abits:]) if two else child
                root = Cat(Const(0, abits), self.bank[w]) if two else 0
                cut = Signal(name=f"cut_{w}")
                cut_any.append(cut)
                descend = Signal(name=f"descend_{w}")     # a compare that goes on
                m.d.comb += descend.eq(compare & (node.feature != leaf_id)
                                       & (level != cfg.max_depth))
                raddr = Mux(start, root, child_addr)
                with m.If(start):
                    m.d.sync += [busy.eq(1), compare.eq(0), addr.eq(root), level.eq(0)]
                with m.Elif(compare):
                    m.d.sync += compare.eq(0)
                    with m.If(node.feature == leaf_id):
                        m.d.sync += [self.leaf[w].eq(node.threshold), busy.eq(0)]
                    with m.Elif(level == cfg.max_depth):
                        m.d.comb += cut.eq(1)
                        m.d.sync += [self.leaf[w].eq(0), busy.eq(0)]
                    with m.Else():
                        m.d.sync += [addr.eq(child_addr), level.eq(level + 1)]
                with m.Elif(busy):
                    m.d.sync += compare.eq(1)
                if w % 2 == 1:
                    # The read/write port: a write waits out this walker's fetch cycle.
                    fetch = start | descend
                    pend = Signal(name=f"wr_pend_{c}")
                    m.d.sync += pend.eq(self.wr_en & fetch)
                    m.d.comb += [rd.addr.eq(Mux(fetch, raddr, waddr)),
                                 wr.addr.eq(Mux(fetch, raddr, waddr)),
                                 wr.en.eq((self.wr_en | pend) & ~fetch)]
                else:
                    m.d.comb += rd.addr.eq(raddr)
            if len(ports) == 1:
                m.d.comb += [wr.addr.eq(waddr), wr.en.eq(self.wr_en)]
        with m.If(Cat(cut_any).any()):
            m.d.sync += self.overrun.eq(1)
        return m
