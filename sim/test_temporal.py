"""cocotb module: the temporal Gabor stage (:class:`tauflow.rtl.temporal_gabor.TemporalGabor`)
against the bit-accurate model (``tests/test_rtl_temporal.py``).

Test data (:func:`tauflow.sim.runner.load_data`): ``config`` (``"default"`` or
``"small"``); ``dog`` ``(frames, H, W)`` input codes; the model's ``re``, ``im``
``(frames, F, H, W)`` and ``full`` ``(frames,)`` (1 where the frame ends a window of
``nt`` input frames); ``stall_in``, ``stall_out``, ``seed``, ``stall_scale``
(:meth:`~tauflow.sim.streams.Stall.named`); ``cycles`` (the stage's cycles per pixel) and
``latency`` (cycles from an input transfer to the output's ``valid``), both checked
exactly when nothing stalls; ``timeout``, ``drain`` (cycles).  Writes ``stats.json``
(cycles, pixels, first_out) into the run directory.
"""

from __future__ import annotations

import json

import cocotb
import numpy as np

from tauflow.model.config import DEFAULT, small_config
from tauflow.rtl.layouts import dog_layout, temporal_layout
from tauflow.sim.runner import load_data
from tauflow.sim.streams import Stall, StreamSink, StreamSource, clock_reset

CONFIGS = {"default": lambda: DEFAULT, "small": small_config}


@cocotb.test()
async def temporal_stream(dut):
    d = load_data()
    cfg = CONFIGS[d["config"]]()
    dogs = np.asarray(d["dog"])
    re, im, full = np.asarray(d["re"]), np.asarray(d["im"]), np.asarray(d["full"])
    n, h, w = dogs.shape
    scale = int(d["stall_scale"])

    await clock_reset(dut)
    src = StreamSource(dut, "i", dog_layout(cfg),
                       stall=Stall.named(d["stall_in"], d["seed"], scale=scale))
    sink = StreamSink(dut, "o", temporal_layout(cfg),
                      stall=Stall.named(d["stall_out"], d["seed"], phase=1, scale=scale))
    src.send({"dog": int(dogs[f, y, x]), "sof": int(y == 0 and x == 0),
              "eol": int(x == w - 1)}
             for f in range(n) for y in range(h) for x in range(w))
    await sink.wait(dogs.size, timeout_cycles=int(d["timeout"]))
    await sink.assert_empty(cycles=int(d["drain"]))
    assert src.idle, "input beats left over"

    bad = []
    for k, g in enumerate(sink.beats):
        f, rem = divmod(k, h * w)
        y, x = divmod(rem, w)
        want = {"full": int(full[f]), "sof": int(y == 0 and x == 0), "eol": int(x == w - 1),
                "re": re[f, :, y, x].tolist() if full[f] else g["re"],
                "im": im[f, :, y, x].tolist() if full[f] else g["im"]}
        if g != want:
            bad.append(f"frame {f} (y={y}, x={x}): got {g}, model {want}")
    assert not bad, f"{len(bad)} of {dogs.size} beats differ from the model; first {bad[0]}"

    cin, cout = np.array(src.cycles), np.array(sink.cycles)
    if d["stall_in"] == "none" and d["stall_out"] == "none":
        lat = cout - cin
        assert np.all(lat == int(d["latency"])), (
            f"latency {sorted(set(lat.tolist()))[:5]} != {d['latency']}")
        gap = np.diff(cin)
        assert np.all(gap == int(d["cycles"])), (
            f"input interval {sorted(set(gap.tolist()))[:5]} != {d['cycles']}")
    cycles = int(cout[-1] - cin[0] + 1)
    with open("stats.json", "w") as fh:
        json.dump({"cycles": cycles, "pixels": int(dogs.size),
                   "first_out": int(cout[0] - cin[0])}, fh)
    dut._log.info("%d pixels, %d cycles, %.2f cycles/pixel", dogs.size, cycles,
                  cycles / dogs.size)
