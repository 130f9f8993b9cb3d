"""Stream source and sink for fast unit tests of RTL stages under ``amaranth.sim``.

(The cocotb + Verilator benches use ``tauflow.sim``; this is the small in-process tier.)
"""

from __future__ import annotations

import numpy as np
import pytest
from amaranth.sim import Simulator

from conftest import record_beats

__all__ = ["STALLS", "REGRESS_ONLY", "STALL_PARAMS", "stall_fn", "frame_beats", "plain",
           "as_columns", "run_stream"]

from tauflow.sim.stalls import STALLS, pattern  # the three handshake patterns of every data test

#: Patterns whose cases run in ``make regress`` only (``slow``): the periodic pattern is
#: the random one's handshakes at a fixed phase, so ``make test`` keeps none and random.
REGRESS_ONLY = ("periodic",)
#: :data:`STALLS` as ``parametrize`` values, :data:`REGRESS_ONLY` marked ``slow``.
STALL_PARAMS = [pytest.param(s, marks=pytest.mark.slow) if s in REGRESS_ONLY else s
                for s in STALLS]


def stall_fn(kind: str, seed: int, period: int = 3):
    """``f() -> bool``: stall this cycle?  The patterns of :mod:`tauflow.sim.stalls`:
    ``periodic`` one cycle in ``period``, ``random`` seeded, probability 1/3."""
    p = {"none": pattern("none"), "periodic": pattern("periodic", go=period - 1, stall=1),
         "random": pattern("random", p=1 / 3)}[kind]
    go = p.decisions(seed)
    return lambda: not next(go)


def frame_beats(frames: dict, shape: tuple[int, int], n_frames: int) -> list[dict]:
    """Raster-order beats of ``n_frames`` frames: ``frames`` maps a payload field to an
    ``(n_frames, H, W)`` array; ``sof`` / ``eol`` added."""
    h, w = shape
    beats = []
    for f in range(n_frames):
        for y in range(h):
            for x in range(w):
                b = {k: int(np.asarray(v)[f, y, x]) for k, v in frames.items()}
                b["sof"] = int(y == 0 and x == 0)
                b["eol"] = int(x == w - 1)
                beats.append(b)
    return beats


def plain(v):
    """A sampled payload field as an int, or a (nested) list of ints for array fields."""
    try:
        return int(v)
    except TypeError:
        return [plain(x) for x in v]


def as_columns(got: list[dict]) -> dict:
    """Output beats (dicts) as one array per field (array fields ``(n, ...)``)."""
    return {k: np.array([g[k] for g in got]) for k in got[0]} if got else {"sof": []}


def run_stream(dut, beats, n_out: int, *, stall_in="none", stall_out="none", seed=0,
               drain: int = 200, max_cycles: int = 10_000_000):
    """Drive ``beats`` into ``dut.i``, collect ``n_out`` beats from ``dut.o`` (as
    dicts of the output fields), then check nothing more comes out for ``drain``
    cycles.  Returns ``(beats_out, cycles)``; ``run_stream.last_cycles`` holds the
    cycle of every input and output transfer (same clock)."""
    sim = Simulator(dut)
    sim.add_clock(1e-8)
    si, so = stall_fn(stall_in, seed), stall_fn(stall_out, seed + 1)
    got = []
    fields = list(dut.o.payload.shape().members)
    cycles = [0]
    t_in, t_out = [], []

    async def source(ctx):
        n = 0
        for b in beats:
            while si():
                await ctx.tick()
                n += 1
            ctx.set(dut.i.valid, 1)
            ctx.set(dut.i.payload, b)
            while True:
                _, _, ready = await ctx.tick().sample(dut.i.ready)
                n += 1
                if ready:
                    break
            t_in.append(n)
            ctx.set(dut.i.valid, 0)

    async def sink(ctx):
        n = 0
        while len(got) < n_out:
            ready = not so()
            ctx.set(dut.o.ready, ready)
            _, _, valid, payload = await ctx.tick().sample(dut.o.valid, dut.o.payload)
            n += 1
            if n > max_cycles:
                raise TimeoutError(f"only {len(got)} of {n_out} beats in {n} cycles")
            if valid and ready:
                got.append({f: plain(payload[f]) for f in fields})
                t_out.append(n)
        cycles[0] = n
        ctx.set(dut.o.ready, 1)
        for _ in range(drain):
            _, _, valid = await ctx.tick().sample(dut.o.valid)
            assert not valid, "more output beats than input beats"

    sim.add_testbench(source, background=True)
    sim.add_testbench(sink)
    sim.run()
    run_stream.last_cycles = (np.array(t_in), np.array(t_out))
    return got, cycles[0]



def frame_columns(frames: dict) -> dict:
    """Raster-order columns (``tauflow.sim.runner.run_stream`` inputs) of ``(n, H, W)``
    arrays, ``sof`` / ``eol`` added."""
    a = {k: np.asarray(v) for k, v in frames.items()}
    n, h, w = next(iter(a.values())).shape
    yy, xx = np.mgrid[0:h, 0:w]
    cols = {k: v.astype(np.int64).ravel() for k, v in a.items()}
    cols["sof"] = np.tile(((yy == 0) & (xx == 0)).ravel(), n).astype(np.int64)
    cols["eol"] = np.tile((xx == w - 1).ravel(), n).astype(np.int64)
    return cols


def run_cocotb(component, *, name: str, layout_in, layout_out, inputs: dict,
               outputs: dict, stall: str, seed: int = 1, scale: int = 1,
               timeout: int | None = None, params: dict | None = None):
    """``component`` under cocotb + Verilator (``tauflow.sim.runner.run_stream``), the
    same ``stall`` pattern on input and output; ``inputs`` / ``outputs`` map payload
    fields to ``(frames, H, W)`` arrays (the model's output).  Asserts every output beat
    equals the model's (fields and framing) and returns the ``StreamResult``."""
    from tauflow.sim import runner
    want = frame_columns(outputs)
    res = runner.run_stream(component, name=name, layout_in=layout_in,
                            layout_out=layout_out, inputs=frame_columns(inputs),
                            stall_in=stall, stall_out=stall, seed=seed, scale=scale,
                            timeout_cycles=timeout, params=params)
    n, h, w = np.asarray(next(iter(outputs.values()))).shape
    bad = np.zeros(n * h * w, bool)
    for k, v in want.items():
        bad |= res.out[k] != v
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        f, rem = divmod(k, h * w)
        got = {f_: int(res.out[f_][k]) for f_ in want}
        exp = {f_: int(want[f_][k]) for f_ in want}
        record_beats(bad.size, n_differing=bad.sum())
        raise AssertionError(f"{bad.sum()} of {bad.size} beats differ from the model; first: "
                             f"frame {f} (y={rem // w}, x={rem % w}): got {got}, model {exp}")
    record_beats(bad.size)
    return res


def cycles_per_pixel(res) -> float:
    """Cycles from the first input transfer to the last output transfer, per beat."""
    return (int(res.cycles_out[-1]) - int(res.cycles_in[0]) + 1) / len(res.cycles_out)
