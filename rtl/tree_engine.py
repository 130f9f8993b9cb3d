"""One tree of the forest: its node memory and the engine that walks it."""

from __future__ import annotations

from amaranth.hdl import Module, Mux, Signal, unsigned
from amaranth.lib import memory, wiring
from amaranth.lib.wiring import In, Out
from amaranth.utils import ceil_log2

from tauflow.model.config import Config
from tauflow.model.nodemem import memory_depth, node_word_bits

from .layouts import features_layout, node_layout, shape_of

__all__ = ["TreeEngine", "node_depth"]


def node_depth(cfg: Config) -> int:
    """Words of each node memory: :func:`tauflow.model.nodemem.memory_depth`."""
    return memory_depth(cfg)


class TreeEngine(wiring.Component):
    """Walks one tree for one feature vector, two cycles per level; with ``walkers=n``
    ``n`` walks at once, two on each copy of the node memory.

    The node memory (``node_depth(cfg)`` words of ``node_word_bits(cfg)``, the
    :mod:`tauflow.model.nodemem` format, initialised from ``words``) is held in
    :meth:`copies_for` ``(walkers) = ceil(walkers / 2)`` identical copies; each copy has
    one synchronous read port per walker it serves (walkers ``2c`` and ``2c + 1`` on copy
    ``c``; latency 1 cycle) and one write port, and the write port writes every copy.  A
    level is a fetch cycle (the node address on the read port) and a compare cycle
    (``features[node.feature] <= node.threshold``, signed, picks the child address; a
    leaf ends the walk).  A walk that visits ``d`` split nodes and a leaf therefore takes
    exactly ``2 * (d + 1)`` cycles: with ``start[w]`` high in cycle 0, ``busy[w]`` is
    high in cycles 1 .. 2d+1 and ``leaf[w]`` holds the leaf value from cycle ``2 * (d +
    1)`` on (``busy[w]`` low).

    On a copy serving two walkers the write port shares its address with the second
    walker's read port (the write address wins while ``wr_en``), so the copy maps to one
    true dual-port block RAM: one read-only port, one read/write port.

    Parameters
    ----------
    cfg : Config
        Formats (``cfg.fx``), ``n_inputs``, ``max_splits``.
    words : list of int
        Initial node words of the tree (``QuantForest.words()[k]``); the rest is zero.
    walkers : int
        Walks in parallel (at least 1); ``ceil(walkers / 2)`` copies of the memory.

    Members
    -------
    features : In(features_layout(cfg)).array(walkers)
        Feature codes of each walk (``cfg.fx.feature``, e.g. signed Q17.6), read in the
        compare cycles: hold them stable while ``busy``.
    start : In(1).array(walkers)
        Begin a walk at the root (node 0) in this cycle (a start while busy restarts
        the walk).
    busy : Out(1).array(walkers)
        A walk is in progress.
    leaf : Out(cfg.fx.leaf).array(walkers)
        Leaf value of the last walk (signed, ``cfg.fx.leaf``, e.g. sQ4.7), valid while
        ``busy`` is low after a walk.
    wr_addr, wr_data, wr_en : In
        Write port of the node memory, all copies (one word per cycle when ``wr_en``);
        write only while no walk is in progress.
    """

    def __init__(self, cfg: Config, *, words=(), walkers: int = 1):
        if walkers < 1:
            raise ValueError("at least one walker")
        self._cfg = cfg
        self._walkers = walkers
        self._depth = node_depth(cfg)
        if len(words) > self._depth:
            raise ValueError(f"{len(words)} nodes do not fit a {self._depth}-word memory")
        self._words = list(words)
        super().__init__({
            "features": In(features_layout(cfg)).array(walkers),
            "start": In(1).array(walkers),
            "busy": Out(1).array(walkers),
            "leaf": Out(shape_of(cfg.fx.leaf)).array(walkers),
            "wr_addr": In(unsigned(ceil_log2(self._depth))),
            "wr_data": In(unsigned(node_word_bits(cfg))),
            "wr_en": In(1),
        })

    @staticmethod
    def copies_for(walkers: int) -> int:
        """Copies of the node memory ``walkers`` walkers need: two ports each."""
        return (walkers + 1) // 2

    @staticmethod
    def memory_bits(cfg: Config, walkers: int = 1) -> int:
        """Node memory bits of one engine: every copy."""
        return TreeEngine.copies_for(walkers) * node_depth(cfg) * node_word_bits(cfg)

    @property
    def depth(self) -> int:
        return self._depth

    @property
    def copies(self) -> int:
        return self.copies_for(self._walkers)

    def elaborate(self, platform):
        cfg = self._cfg
        m = Module()
        leaf_id = (1 << cfg.fx.node_feature_bits) - 1
        for c in range(self.copies):
            mem = memory.Memory(shape=unsigned(node_word_bits(cfg)), depth=self._depth,
                                init=self._words)
            m.submodules["mem" if self.copies == 1 else f"mem_{c}"] = mem
            wr = mem.write_port()
            m.d.comb += [wr.data.eq(self.wr_data), wr.en.eq(self.wr_en)]
            ports = range(2 * c, min(2 * c + 2, self._walkers))
            wr_addr = self.wr_addr
            for w in ports:
                rd = mem.read_port()
                start, busy, features = self.start[w], self.busy[w], self.features[w]
                addr = Signal(range(self._depth), name=f"addr_{w}")
                compare = Signal(name=f"compare_{w}")      # rd.data holds this level's node
                node = node_layout(cfg)(rd.data)
                go_left = features[node.feature] <= node.threshold
                raddr = Mux(start, 0, addr)
                if w % 2 == 1:
                    raddr = Mux(self.wr_en, self.wr_addr, raddr)
                    wr_addr = raddr
                m.d.comb += rd.addr.eq(raddr)
                with m.If(start):
                    m.d.sync += [busy.eq(1), compare.eq(1)]
                with m.Elif(compare):
                    m.d.sync += compare.eq(0)
                    with m.If(node.feature == leaf_id):
                        m.d.sync += [self.leaf[w].eq(node.threshold), busy.eq(0)]
                    with m.Else():
                        m.d.sync += addr.eq(Mux(go_left, node.left, node.right))
                with m.Elif(busy):
                    m.d.sync += compare.eq(1)
            m.d.comb += wr.addr.eq(wr_addr)
        return m
