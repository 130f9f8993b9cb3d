"""Stream glue of the pipeline, in one place: a register, a queue, a fork and a join.

Every link between stages is an ``amaranth.lib.stream`` interface (``valid`` with the
payload, ``ready`` back); a beat moves in a cycle where both are high.  The helpers
here add no latency of their own except the register (one cycle) and the queue (the
FIFO's).  Payloads are the caller's: the fork and the join only handshake.
"""

from __future__ import annotations

from functools import reduce
from operator import and_

from amaranth.hdl import Module, Shape, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.lib.wiring import In, Out

__all__ = ["StreamRegister", "queue", "fork", "join"]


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


def queue(layout, depth: int) -> SyncFIFOBuffered:
    """A first-in first-out queue of ``depth`` beats of ``layout`` (``w_en`` / ``w_rdy``
    in, ``r_rdy`` / ``r_en`` out; read latency 1 behind the buffered output)."""
    return SyncFIFOBuffered(width=Shape.cast(layout).width, depth=depth)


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
