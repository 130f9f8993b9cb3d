"""cocotb side: clock and reset, payload packing, stream source and sink with stalls
(the patterns of :mod:`tauflow.sim.stalls`).

Payloads are packed and unpacked from the Amaranth layouts of ``rtl/layouts.py``
(:class:`~tauflow.sim.payload.Codec`); a beat is a nested ``dict`` (struct fields) /
``list`` (array elements) of Python ints, or an already packed int.  Amaranth names the
stream ports of a component's port ``i`` as ``i__valid``, ``i__ready``, ``i__payload`` in
the Verilog; :class:`StreamSource` and :class:`StreamSink` take that prefix.

Handshake timing: both sample ``valid`` / ``ready`` / ``payload`` at the falling clock edge
(everything settled, nothing changes before the rising edge, where the transfer
happens) and drive their outputs just after the rising edge.  The cycle number of a
transfer is the index of the rising edge at which it happened, counted from time 0 with
the clock's period, so the source's and the sink's cycle numbers compare directly.
"""

from __future__ import annotations

from collections import deque

import cocotb
from cocotb.clock import Clock
from cocotb.triggers import ClockCycles, FallingEdge, RisingEdge
from cocotb.utils import get_sim_time

from .payload import Codec
from .stalls import STALLS, Pattern, pattern

__all__ = ["Codec", "Stall", "StreamSource", "StreamSink", "clock_reset", "STALLS",
           "PERIOD_NS"]


class Stall:
    """A stall pattern (:class:`~tauflow.sim.stalls.Pattern`) with its seed: iterating
    gives the endless decisions, ``True`` lets a beat go (source: a new beat may start;
    sink: ``ready`` high), ``False`` stalls."""

    def __init__(self, pattern: Pattern, seed: int = 0):
        self.pattern, self.seed = pattern, seed

    def __iter__(self):
        return self.pattern.decisions(self.seed)

    @property
    def name(self) -> str:
        return self.pattern.spec

    def __repr__(self):
        return f"Stall({self.pattern.spec}, seed={self.seed})"

    @classmethod
    def none(cls) -> "Stall":
        return cls(pattern("none"))

    @classmethod
    def periodic(cls, go: int = 3, stall: int = 2) -> "Stall":
        """``go`` cycles on, then ``stall`` cycles off, repeated."""
        return cls(pattern("periodic", go=go, stall=stall))

    @classmethod
    def random(cls, p_stall: float = 0.3, seed: int = 0, *, burst: int = 1) -> "Stall":
        """Stall a fraction ``p_stall`` of the cycles, seeded; ``burst`` more than 1:
        stall runs of mean ``burst`` cycles (the ``random`` kind of
        :mod:`~tauflow.sim.stalls`)."""
        return cls(pattern("random", p=p_stall, burst=burst), seed)

    @classmethod
    def named(cls, name: str, seed: int = 0, *, phase: int = 0, scale: int = 1) -> "Stall":
        """The standard patterns of :data:`STALLS`: ``periodic`` 3 on / 2 off, ``random``
        p = 0.3; ``phase`` (and ``seed``) tell the input's pattern from the output's.
        ``scale`` stretches the stalls: a stage that takes ``n`` cycles per beat hides
        stalls shorter than ``n``, so test it with ``scale`` about ``n``."""
        if name == "none":
            return cls.none()
        if name == "periodic":
            return cls.periodic((3 + phase) * scale, (2 + phase) * scale)
        if name == "random":
            return cls.random(0.3, seed * 2 + phase, burst=scale)
        raise ValueError(f"unknown stall pattern {name!r} (one of {STALLS})")


#: The clock period (ns) of the cocotb benches.
PERIOD_NS = 10


async def clock_reset(dut, *, period_ns: int = PERIOD_NS, cycles: int = 2) -> Clock:
    """Start the clock on ``dut.clk`` and hold ``dut.rst`` for ``cycles`` cycles."""
    clock = Clock(dut.clk, period_ns, unit="ns")
    clock.start()
    dut.rst.value = 1
    await ClockCycles(dut.clk, cycles)
    await RisingEdge(dut.clk)
    dut.rst.value = 0
    return clock


class _Port:
    def __init__(self, dut, prefix: str, layout, stall: Stall | None, period_ns: int):
        self.clk = dut.clk
        self.valid = getattr(dut, f"{prefix}__valid")
        self.ready = getattr(dut, f"{prefix}__ready")
        self.payload = getattr(dut, f"{prefix}__payload")
        self.codec = None if layout is None else Codec(layout)
        self.stall = iter(stall or Stall.none())
        self.period_ns = period_ns

    def cycle(self) -> int:
        """Index of the next rising edge (called at a falling edge)."""
        return int(get_sim_time("ns") // self.period_ns) + 1


class StreamSource(_Port):
    """Drives ``<prefix>__valid`` / ``__payload`` from a queue of beats, inserting idle
    cycles by ``stall`` between beats (``valid`` is never withdrawn before a transfer).
    ``layout`` ``None``: beats are packed ints.

    Attributes
    ----------
    cycles : list of int
        Cycle of each transfer, in order.
    """

    def __init__(self, dut, prefix: str, layout, *, stall: Stall | None = None,
                 period_ns: int = PERIOD_NS):
        super().__init__(dut, prefix, layout, stall, period_ns)
        self.queue: deque = deque()
        self.cycles: list[int] = []
        self.valid.value = 0
        self._busy = False
        self._task = cocotb.start_soon(self._run())

    def send(self, beats) -> None:
        """Queue beats (nested dicts / lists, or already packed ints)."""
        for b in beats:
            self.queue.append(int(b) if isinstance(b, int) else self.codec.pack(b))

    @property
    def idle(self) -> bool:
        return not self.queue and not self._busy

    async def wait_idle(self, timeout_cycles: int = 1_000_000) -> None:
        for _ in range(timeout_cycles):
            if self.idle:
                return
            await RisingEdge(self.clk)
        raise TimeoutError(f"source still has {len(self.queue)} beats queued")

    async def _run(self):
        while True:
            await FallingEdge(self.clk)
            done = self._busy and bool(self.ready.value)
            cyc = self.cycle()
            await RisingEdge(self.clk)
            if done:
                self.cycles.append(cyc)
                self._busy = False
            go = next(self.stall)
            if not self._busy and self.queue and go:
                self.payload.value = self.queue.popleft()
                self._busy = True
            self.valid.value = int(self._busy)


class StreamSink(_Port):
    """Receives beats on ``<prefix>__valid`` / ``__payload``, driving ``__ready`` by
    ``stall``.  ``layout`` ``None``: beats are kept as packed ints.

    Attributes
    ----------
    beats : list
        Unpacked beats, in order.
    cycles : list of int
        Cycle of each transfer.
    """

    def __init__(self, dut, prefix: str, layout, *, stall: Stall | None = None,
                 period_ns: int = PERIOD_NS):
        super().__init__(dut, prefix, layout, stall, period_ns)
        self.beats: list = []
        self.cycles: list[int] = []
        self.ready.value = 0
        self._ready = False
        self._force_ready = False
        self._task = cocotb.start_soon(self._run())

    async def wait(self, n: int, timeout_cycles: int = 1_000_000) -> list:
        """Wait until ``n`` beats have arrived in all; returns :attr:`beats`."""
        for _ in range(timeout_cycles):
            if len(self.beats) >= n:
                return self.beats
            await RisingEdge(self.clk)
        raise TimeoutError(f"{len(self.beats)} of {n} beats after {timeout_cycles} cycles")

    async def assert_empty(self, cycles: int = 100) -> None:
        """Hold ``ready`` high for ``cycles`` cycles and fail if any beat arrives."""
        n = len(self.beats)
        self._force_ready = True
        await ClockCycles(self.clk, cycles)
        self._force_ready = False
        if len(self.beats) != n:
            raise AssertionError(f"{len(self.beats) - n} beats left over after the "
                                 f"expected {n}: first {self.beats[n]}")

    async def _run(self):
        while True:
            await FallingEdge(self.clk)
            if self._ready and bool(self.valid.value):
                v = self.payload.value.to_unsigned()
                self.beats.append(v if self.codec is None else self.codec.unpack(v))
                self.cycles.append(self.cycle())
            await RisingEdge(self.clk)
            go = next(self.stall)
            self._ready = go or self._force_ready
            self.ready.value = int(self._ready)
