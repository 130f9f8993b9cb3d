"""Simulation back end of the driver: cocotbext-axi's ``AxiLiteMaster`` in a cocotb
test, for :class:`~tauflow.driver.AsyncTauflow`."""

from __future__ import annotations

from . import BusError

__all__ = ["AxiLiteSim"]


class AxiLiteSim:
    """Register accesses through an ``AxiLiteMaster`` (``master``) on the core's
    ``s_axil``; :meth:`idle` waits ``poll_cycles`` cycles of ``clock``; :meth:`wait_irq`
    returns at once while the core's ``irq`` (a handle, if given) is high, else at its
    rising edge, as an interrupt handler would (no time limit then: wrap the driver call
    in cocotb's ``with_timeout`` for one); without the handle, after ``poll_cycles``
    cycles.  A response other than OKAY raises :class:`~tauflow.driver.BusError`."""

    def __init__(self, master, clock, *, irq=None, poll_cycles: int = 64):
        self.master, self.clock, self.poll_cycles = master, clock, poll_cycles
        self.irq = irq

    async def read(self, offset: int) -> int:
        r = await self.master.read(offset, 4)
        if int(r.resp):
            raise BusError(f"read of 0x{offset:02x} answered {r.resp!r}")
        return int.from_bytes(bytes(r.data), "little")

    async def write(self, offset: int, value: int) -> None:
        r = await self.master.write(offset, int(value).to_bytes(4, "little"))
        if int(r.resp):
            raise BusError(f"write of 0x{value:08x} to 0x{offset:02x} answered {r.resp!r}")

    async def idle(self) -> None:
        from cocotb.triggers import ClockCycles
        await ClockCycles(self.clock, self.poll_cycles)

    async def wait_irq(self) -> None:
        from cocotb.triggers import ClockCycles, RisingEdge
        if self.irq is None:
            await ClockCycles(self.clock, self.poll_cycles)
        elif not self.irq.value:
            await RisingEdge(self.irq)      # no per-cycle wake-ups while the line is low
