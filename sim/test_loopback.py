"""cocotb module for :mod:`tauflow.sim.loopback` (``tests/test_sim.py``)."""

from __future__ import annotations

import cocotb

from tauflow.sim.loopback import LAYOUT
from tauflow.sim.runner import load_data
from tauflow.sim.streams import Stall, StreamSink, StreamSource, clock_reset


@cocotb.test()
async def loopback(dut):
    d = load_data()
    await clock_reset(dut)
    src = StreamSource(dut, "i", LAYOUT, stall=Stall.named(d["stall_in"], d["seed"]))
    sink = StreamSink(dut, "o", LAYOUT, stall=Stall.named(d["stall_out"], d["seed"],
                                                            phase=1))
    a, b = d["a"], d["b"]
    beats = [{"a": int(a[k]), "b": [int(v) for v in b[k]], "last": int(k == len(a) - 1)}
             for k in range(len(a))]
    src.send(beats)
    await sink.wait(len(beats), timeout_cycles=20 * len(beats) + 100)
    await sink.assert_empty()
    assert src.idle
    for k, got in enumerate(sink.beats):
        want = dict(beats[k], a=((beats[k]["a"] + 1 + 256) % 512) - 256)
        assert got == want, f"beat {k}: {got} != {want}"
    lat = [o - i for i, o in zip(src.cycles, sink.cycles)]
    if d["stall_out"] == "none":
        assert set(lat) == {2}, f"latency {sorted(set(lat))}"
    if d["stall_in"] == "none" and d["stall_out"] == "none":
        assert src.cycles == list(range(src.cycles[0], src.cycles[0] + len(beats)))
