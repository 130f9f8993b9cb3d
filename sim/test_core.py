"""cocotb test of the whole core (:class:`tauflow.rtl.core.Core`) through its AXI ports,
with cocotbext-axi's ``AxiStreamSource`` / ``AxiStreamSink``, ``AxiLiteMaster`` and, for
the external frame store, ``AxiRam`` (driven by ``tests/test_rtl_core.py``).

The registers are driven through the Python driver (:class:`tauflow.driver.AsyncTauflow`
over its cocotbext-axi back end :class:`tauflow.driver.simulation.AxiLiteSim`), raw
offsets only for the bus tests (``reads``, ``during`` ``"r"`` / ``"w"``).

Test data (:func:`tauflow.sim.runner.load_data`): ``cfg`` (the core's configuration,
``Config.describe()``), ``frames`` (camera frames, uint8
``(n, H, W)``), ``n_out`` (result beats awaited), ``out_bytes`` (bytes per result beat),
``pause`` (``"none"``, ``"periodic"`` or ``"random"``: pause generators on the video
source, the result sink and every channel of the RAM; ``"long"``, ``"silent-memory"``:
:data:`ROLES`), ``seed``, ``threshold`` (optional:
an energy threshold code the driver sets before the video starts), ``reads`` (offsets
read after the last result), ``during`` (register traffic while streaming: ``[packet
index, "w" or "r", offset, value]``, or ``[packet index, "threshold", 0, code]``, or
``[packet index, "forest", 0, 0]``: the driver loads ``forest_words`` (node words per
tree) and commits; done once that packet has been taken), ``irq`` (optional: interrupt
causes the driver enables before the video; an interrupt handler then waits for
``irq``, records and clears the pending causes), ``packets`` (optional: the lines to
send, ``[pixels, sof]``, instead of ``frames``'), ``reset_at`` (optional: reset after
that many packets, then send the rest), ``ram_bytes`` (0: no ``m_axi`` port).  Each
line is sent as one AXI4-Stream packet (``tlast`` on its last pixel), ``tuser`` on the
first pixel of each frame.
``faults`` (optional, with ``ram_bytes``): error responses of the RAM
(:mod:`tauflow.sim.faults` spec strings).  After the last result: ``clear_status``
(optional: STATUS fields the driver clears, then reads STATUS again), ``irq_after``
(optional: causes the driver enables, then clears, the ``irq`` line sampled
``IRQ_SETTLE`` cycles after each).

Result (:func:`~tauflow.sim.runner.save_result`): ``beats`` (hex, one per result beat),
``tuser``, ``tlast`` (per beat), ``regs`` (offset -> [value, resp] of the reads),
``driver`` (after the last result, through the driver: ``probe`` (``Info`` fields),
``counters``, ``status``, ``forest_status``, ``threshold``), ``irq_events`` (per
interrupt served: the cycle and the enabled causes pending),
``line_cycles`` (the cycle each result line arrived), ``resps`` (``[op, offset, resp]``
of the traffic while streaming), ``irq_edges`` (``[cycle, level]`` of every change of
``irq``, sampled at the falling clock edge after it changes), ``end_cycle`` (the cycle
the checks after the last result began), ``fault_hits`` (the RAM's beats answered with
an error, :attr:`~tauflow.sim.faults.FaultyMemory.hits`), and in ``driver`` also ``irq_pending``,
``status_cleared`` (with ``clear_status``) and ``irq_after`` (``irq`` once enabled,
``irq`` once cleared, IRQ_PENDING then).
"""

from __future__ import annotations

import warnings

import cocotb
from cocotb.triggers import ClockCycles, FallingEdge, RisingEdge
from cocotb.utils import get_sim_time
from cocotbext.axi import (AxiBus, AxiLiteBus, AxiLiteMaster, AxiRam, AxiStreamBus,
                           AxiStreamFrame, AxiStreamSink, AxiStreamSource)

from tauflow.driver import AsyncTauflow
from tauflow.driver.simulation import AxiLiteSim
from tauflow.model.config import Config
from tauflow.sim.faults import FaultyMemory
from tauflow.sim.runner import load_data, save_result
from tauflow.sim.stalls import pattern
from tauflow.sim.streams import PERIOD_NS, clock_reset

warnings.filterwarnings("error", module=r"tauflow\.")


#: The pause patterns (:mod:`tauflow.sim.stalls`): ``periodic`` 3 on / 2 off, ``random``
#: p = 0.3, ``long`` (result sink only; the others random) runs of 200 to 1000 ready
#: cycles between runs of 2000 to 6000 paused ones, ``silent-memory`` (the external
#: memory's five channels only, all together; the video random) runs of 3,000 to 6,000
#: between silences of 10,000 to 20,000 cycles.
PAUSES = {"periodic": pattern("periodic", go=3, stall=2), "random": pattern("random", p=0.3),
          "long": pattern("long", go_min=200, go_max=1000, stall_min=2000, stall_max=6000),
          "silent-memory": pattern("long", go_min=3000, go_max=6000, stall_min=10000,
                                   stall_max=20000)}
#: Of each pause pattern: (the video source's, the result sink's, the memory's).
ROLES = {"long": ("random", "long", "random"),
         "silent-memory": ("random", "random", "silent-memory")}


#: Cycles after a register write that changes ``irq`` before sampling it: the write's
#: response, then the registered ``irq`` (rtl/core.py), with margin.
IRQ_SETTLE = 8


def pauses(kind: str, seed: int):
    """cocotbext-axi pause generator (``True``: pause) of the pattern ``kind``."""
    return (not go for go in PAUSES[kind].decisions(seed))


class TB:
    def __init__(self, dut, d):
        self.dut, self.d = dut, d
        self._t0 = 0
        self.irq_edges = []
        self.faults = None

    @property
    def cycle(self) -> int:
        """Rising edges since the end of the reset (the one ending it is cycle 0)."""
        return (get_sim_time("ns") - self._t0) // PERIOD_NS

    async def start(self):
        await clock_reset(self.dut)
        self._t0 = get_sim_time("ns")
        cocotb.start_soon(self._watch_irq())
        dut, d = self.dut, self.d
        self.src = AxiStreamSource(AxiStreamBus.from_prefix(dut, "s_axis", bus_separator="__"),
                                   dut.clk, dut.rst)
        self.sink = AxiStreamSink(AxiStreamBus.from_prefix(dut, "m_axis", bus_separator="__"),
                                  dut.clk, dut.rst)
        self.axil = AxiLiteMaster(AxiLiteBus.from_prefix(dut, "s_axil", bus_separator="__"),
                                  dut.clk, dut.rst)
        self.drv = AsyncTauflow(AxiLiteSim(self.axil, dut.clk, irq=dut.irq),
                                Config.from_dict(d["cfg"]))
        self.ram = None
        if d["ram_bytes"]:
            self.ram = AxiRam(AxiBus.from_prefix(dut, "m_axi", bus_separator="__"),
                              dut.clk, dut.rst, size=d["ram_bytes"])
            if d.get("faults"):
                self.faults = FaultyMemory(self.ram, d["faults"], cycle=lambda: self.cycle)
        if d["pause"] != "none":
            s = d["seed"]
            src, sink, mem = ROLES.get(d["pause"], (d["pause"],) * 3)
            self.src.set_pause_generator(pauses(src, s))
            self.sink.set_pause_generator(pauses(sink, s + 1))
            if self.ram is not None:
                for k, ch in enumerate((self.ram.write_if.aw_channel, self.ram.write_if.w_channel,
                                        self.ram.write_if.b_channel, self.ram.read_if.ar_channel,
                                        self.ram.read_if.r_channel)):
                    # (a silent memory is silent on every channel at once)
                    ch.set_pause_generator(pauses(mem, s + 2 + (0 if mem == "silent-memory"
                                                               else k)))

    async def _watch_irq(self):
        level = 0
        while True:
            await self.dut.irq.value_change
            await FallingEdge(self.dut.clk)
            v = int(self.dut.irq.value)
            if v != level:
                self.irq_edges.append([self.cycle, v])
                level = v


@cocotb.test()
async def stream(dut):
    d = load_data()
    tb = TB(dut, d)
    await tb.start()
    regs = {}
    if d.get("threshold") is not None:
        await tb.drv.set_threshold(int(d["threshold"]))
    irq_events = []
    handler = None
    if d.get("irq"):
        await tb.drv.enable_irq(*d["irq"])

        async def serve():
            while True:
                causes = await tb.drv.wait_irq(max_polls=1 << 40)
                irq_events.append([tb.cycle, causes])
                await tb.drv.clear_irq(*causes)
        handler = cocotb.start_soon(serve())

    frames = d["frames"]
    n, h, w = frames.shape
    packets = d.get("packets") or [([int(v) for v in frames[f, y]], y == 0)
                                   for f in range(n) for y in range(h)]

    during = {}
    for k, op, off, value in d.get("during") or []:
        during.setdefault(int(k), []).append((op, int(off), int(value)))
    resps = []

    async def send(pk, first=0):
        for k, (pixels, sof) in enumerate(pk, start=first):
            await tb.src.send(AxiStreamFrame(pixels, tuser=[int(sof)] + [0] * (len(pixels) - 1)))
            if k in during:
                await tb.src.wait()      # the packet's pixels have all been taken
            for op, off, value in during.get(k, ()):
                # Register traffic while the video streams.
                if op == "forest":
                    await tb.drv.load_forest(d["forest_words"])
                    continue
                if op == "threshold":
                    await tb.drv.set_threshold(value)
                    continue
                if op == "w":
                    r = await tb.axil.write(off, value.to_bytes(4, "little"))
                else:
                    r = await tb.axil.read(off, 4)
                resps.append([op, off, int(r.resp)])
        await tb.src.wait()

    reset_at = d.get("reset_at")
    if reset_at is not None:
        # Reset in mid-frame: the first packets, then reset, then the rest from scratch.
        await send(packets[:reset_at])
        await ClockCycles(dut.clk, int(d.get("reset_delay", 50)))
        dut.rst.value = 1
        await ClockCycles(dut.clk, 3)
        dut.rst.value = 0
        await RisingEdge(dut.clk)
        tb.sink.clear()
        packets = packets[reset_at:]
    cocotb.start_soon(send(packets, 0 if reset_at is None else reset_at))
    nb = d["out_bytes"]
    beats, tuser, tlast, cyc = [], [], [], []
    limit = d["timeout_cycles"]
    while len(beats) < d["n_out"]:
        if tb.sink.empty():
            left = limit - tb.cycle
            assert left > 0, f"timeout: {len(beats)} of {d['n_out']} result beats"
            await tb.sink.wait(timeout=left * PERIOD_NS, timeout_unit="ns")
            assert not tb.sink.empty(), f"timeout: {len(beats)} of {d['n_out']} result beats"
        fr = tb.sink.recv_nowait()
        data = bytes(fr.tdata)
        assert len(data) % nb == 0
        k = len(data) // nb
        # The sink keeps tuser per byte lane (compacted to one value when all agree).
        users = fr.tuser if isinstance(fr.tuser, list) else [fr.tuser] * len(data)
        for j in range(k):
            beats.append(int.from_bytes(data[j * nb:(j + 1) * nb], "little"))
            tuser.append(int(users[j * nb]))
            tlast.append(int(j == k - 1))
        cyc.append(tb.cycle)
    await ClockCycles(dut.clk, 200)
    assert tb.sink.empty(), "more result beats than pixels"
    if handler is not None:
        handler.cancel()
    for off in d["reads"]:
        r = await tb.axil.read(int(off), 4)
        regs[str(off)] = [int.from_bytes(bytes(r.data), "little"), int(r.resp)]
    drv = tb.drv
    info = await drv.probe()
    end_cycle = tb.cycle
    driver = {"probe": {"id": info.id, "version": list(info.version),
                        "frame": list(info.frame), "build": info.build},
              "counters": await drv.counters(), "status": await drv.status(),
              "forest_status": await drv.forest_status(), "threshold": await drv.threshold(),
              "irq_pending": await drv.irq_pending()}
    if d.get("clear_status"):
        await drv.clear_status(*d["clear_status"])
        driver["status_cleared"] = await drv.status()
    if d.get("irq_after"):
        await drv.enable_irq(*d["irq_after"])
        await ClockCycles(dut.clk, IRQ_SETTLE)
        on = int(dut.irq.value)
        await drv.clear_irq(*d["irq_after"])
        await ClockCycles(dut.clk, IRQ_SETTLE)
        driver["irq_after"] = [on, int(dut.irq.value), await drv.irq_pending()]
    save_result({"beats": [f"{v:x}" for v in beats], "tuser": tuser, "tlast": tlast,
                 "regs": regs, "driver": driver, "irq_events": irq_events,
                 "line_cycles": cyc, "resps": resps, "irq_edges": tb.irq_edges,
                 "end_cycle": end_cycle,
                 "fault_hits": tb.faults.hits if tb.faults else []})
