"""Stream glue of the pipeline, in one place: a register, a queue, a fork and a join.

Every link between stages is an ``amaranth.lib.stream`` interface (``valid`` with the
payload, ``ready`` back); a beat moves in a cycle where both are high.  The helpers
here add no latency of their own except the register (one cycle) and the queue (the
FIFO's; :class:`RegisteredQueue`'s).  Payloads are the caller's: the fork and the join
only handshake.
"""

from __future__ import annotations

from functools import reduce
from operator import and_

from amaranth.hdl import Cat, Module, Mux, Shape, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.fifo import SyncFIFO, SyncFIFOBuffered
from amaranth.lib.wiring import In, Out

from .bram import BankedMemory

__all__ = ["StreamRegister", "RegisteredQueue", "queue", "fork", "join"]


class StreamRegister(wiring.Component):
    """One beat of buffering: a register between a producer that holds its whole
    datapath while its output waits and a consumer that keeps a beat on its input for
    the cycles it works on it.  Without it the two take turns (the producer computes the
    next beat only once the consumer has finished with the last: their cycles per pixel
    add up); with it they overlap.  ``i.ready`` is ``~full | o.ready``.

    Parameters
    ----------
    layout : the payload
    """

    def __init__(self, layout):
        super().__init__({"i": In(stream.Signature(layout)), "o": Out(stream.Signature(layout))})

    def elaborate(self, platform):
        m = Module()
        m.d.comb += self.i.ready.eq(~self.o.valid | self.o.ready)
        with m.If(self.i.valid & self.i.ready):
            m.d.sync += [self.o.valid.eq(1), self.o.payload.eq(self.i.payload)]
        with m.Elif(self.o.ready):
            m.d.sync += self.o.valid.eq(0)
        return m


class RegisteredQueue(wiring.Component):
    """A first-in first-out queue whose block RAM reads are registered before any logic:
    the ports of :class:`~amaranth.lib.fifo.SyncFIFOBuffered` (``w_data`` / ``w_en`` /
    ``w_rdy``, ``r_data`` / ``r_rdy`` / ``r_en``, ``level``), its ``depth`` words in a
    :class:`~.bram.BankedMemory` (each bank's read data registered, the banks selected
    after), read ahead into an output queue of :attr:`AHEAD` beats in distributed memory.

    Rules: a read is issued while the memory holds a word and the output queue has room
    for it and the reads in flight (``out.level + in flight < AHEAD``), so a beat a cycle
    passes through; a beat written to the empty queue is readable (``r_rdy``) 4 cycles
    later (2 for ``SyncFIFOBuffered``).  ``w_rdy`` while the memory holds fewer than
    ``depth`` words; ``level`` counts every beat held (at most ``depth + AHEAD``).
    """

    #: The output queue's beats: room for the reads in flight (``BankedMemory.LATENCY``),
    #: the beat on ``r_data`` and the read issued this cycle, so a beat a cycle.
    AHEAD = BankedMemory.LATENCY + 2

    def __init__(self, *, width: int, depth: int):
        self.width, self.depth = width, depth
        super().__init__({"w_data": In(width), "w_en": In(1), "w_rdy": Out(1),
                          "r_data": Out(width), "r_en": In(1), "r_rdy": Out(1),
                          "level": Out(range(depth + self.AHEAD + 1))})

    def elaborate(self, platform):
        m = Module()
        d, lat = self.depth, BankedMemory.LATENCY
        m.submodules.storage = mem = BankedMemory(width=self.width, depth=d)
        m.submodules.out = out = SyncFIFO(width=self.width, depth=self.AHEAD)
        produce, consume = Signal(range(d)), Signal(range(d))
        stored = Signal(range(d + 1))
        flight = Signal(lat)                 # bit k: a read issued k + 1 cycles ago
        n_flight = sum(flight[k] for k in range(lat))
        write = self.w_en & self.w_rdy
        issue = (stored != 0) & (out.level + n_flight < self.AHEAD)
        m.d.comb += [
            self.w_rdy.eq(stored != d),
            mem.en.eq(1), mem.w_addr.eq(produce), mem.w_data.eq(self.w_data),
            mem.w_en.eq(write), mem.r_addr.eq(consume),
            out.w_data.eq(mem.r_data), out.w_en.eq(flight[lat - 1]),
            self.r_data.eq(out.r_data), self.r_rdy.eq(out.r_rdy), out.r_en.eq(self.r_en),
            self.level.eq(stored + n_flight + out.level),
        ]
        m.d.sync += flight.eq(Cat(issue, flight[:-1]))
        with m.If(write):
            m.d.sync += produce.eq(Mux(produce == d - 1, 0, produce + 1))
        with m.If(issue):
            m.d.sync += consume.eq(Mux(consume == d - 1, 0, consume + 1))
        with m.If(write & ~issue):
            m.d.sync += stored.eq(stored + 1)
        with m.Elif(issue & ~write):
            m.d.sync += stored.eq(stored - 1)
        return m


def queue(layout, depth: int, registered: bool = False):
    """A first-in first-out queue of ``depth`` beats of ``layout`` (``w_en`` / ``w_rdy``
    in, ``r_rdy`` / ``r_en`` out): :class:`~amaranth.lib.fifo.SyncFIFOBuffered` (read
    latency 1 behind the buffered output: its memory's read data is ``r_data``), or with
    ``registered`` a :class:`RegisteredQueue` (for block RAM queues on a fast clock)."""
    width = Shape.cast(layout).width
    if registered:
        return RegisteredQueue(width=width, depth=depth)
    return SyncFIFOBuffered(width=width, depth=depth)


def fork(m: Module, valid, ready, outs) -> None:
    """One input beat (``valid`` / ``ready``) to every output of ``outs``, a list of
    ``(valid, ready)`` pairs (a stream's, or a queue's ``w_en`` / ``w_rdy``).  Each
    output takes the beat once; the input moves in the cycle the last one takes it, so
    the outputs may take it in different cycles and none sees it twice."""
    done = [Signal(name=f"fork_done_{k}") for k in range(len(outs))]
    all_ok = reduce(and_, [r | d for (_, r), d in zip(outs, done)])
    for (v, _), d in zip(outs, done):
        m.d.comb += v.eq(valid & ~d)
    m.d.comb += ready.eq(all_ok)
    with m.If(valid & all_ok):
        m.d.sync += [d.eq(0) for d in done]
    with m.Else():
        for (v, r), d in zip(outs, done):
            with m.If(v & r):
                m.d.sync += d.eq(1)


def join(m: Module, srcs, valid, ready) -> None:
    """The beats at the heads of the streams ``srcs`` leave together as one output beat
    (``valid`` / ``ready``): each source moves only when every source has a beat and the
    output is taken."""
    m.d.comb += valid.eq(reduce(and_, [s.valid for s in srcs]))
    for s in srcs:
        m.d.comb += s.ready.eq(reduce(and_, [t.valid for t in srcs if t is not s], ready))
