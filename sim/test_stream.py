"""Generic cocotb module behind :func:`tauflow.sim.runner.run_stream`: one input stream,
one output stream, packed beats in, packed beats and transfer cycles out.

Test data: ``beats_in`` (hex strings), ``n_out``, ``i`` / ``o`` (port prefixes),
``stall_in``, ``stall_out``, ``seed``, ``scale``, ``timeout_cycles``, ``const`` (values
of other input ports, held from reset on).  Result (:func:`~tauflow.sim.runner.save_result`):
``beats_out`` (hex strings), ``cycles_in``, ``cycles_out``.
"""

from __future__ import annotations

import cocotb

from tauflow.sim.runner import load_data, save_result
from tauflow.sim.streams import Stall, StreamSink, StreamSource, clock_reset


@cocotb.test()
async def stream(dut):
    d = load_data()
    for port, value in d["const"].items():
        getattr(dut, port).value = int(value)
    await clock_reset(dut)
    src = StreamSource(dut, d["i"], None,
                       stall=Stall.named(d["stall_in"], d["seed"], scale=d["scale"]))
    sink = StreamSink(dut, d["o"], None,
                      stall=Stall.named(d["stall_out"], d["seed"], phase=1, scale=d["scale"]))
    src.send(int(h, 16) for h in d["beats_in"])
    try:
        await sink.wait(d["n_out"], timeout_cycles=d["timeout_cycles"])
        await sink.assert_empty(max(100, 8 * d["scale"]))
        assert src.idle, f"{len(src.queue)} input beats not taken"
    finally:
        save_result({"beats_out": [f"{v:x}" for v in sink.beats],
                     "cycles_in": src.cycles, "cycles_out": sink.cycles})
