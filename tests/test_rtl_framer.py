"""The input framer (rtl/framer.py) under amaranth.sim: every malformed-frame case of the
README's rule, against a reference written from that rule (``helpers.mend``).

Each case is a list of packets (a packet: the pixels of one ``tlast``-terminated line,
``sof`` on its first pixel when it begins a frame).  The framer must emit exactly
``width * height`` beats per frame begun, the pixels of the mended frames, framing
regenerated, and report each malformation with its kind, under no and random stalls.
"""

from __future__ import annotations

import numpy as np
import pytest
from amaranth.sim import Simulator

from tauflow.model.config import small_config
from tauflow.rtl.framer import FrameError, Framer
from tauflow.sim.stalls import pattern

from conftest import record_beats, record_count
from helpers import mend

W, H = 6, 4


def run(packets, *, stall=False, seed=0):
    """Beats out and errors reported (the packets must end with a whole frame)."""
    dut = Framer(cfg=small_config(), width=W, height=H)
    beats = [(px, int(sof and k == 0), int(k == len(pixels) - 1))
             for pixels, sof in packets for k, px in enumerate(pixels)]
    stalls = pattern("random", p=0.3) if stall else pattern("none")
    go_in, go_out = stalls.decisions(seed), stalls.decisions(seed + 1)
    got, errors = [], []

    async def source(ctx):
        for px, sof, eol in beats:
            while not next(go_in):
                await ctx.tick()
            ctx.set(dut.i.valid, 1)
            ctx.set(dut.i.payload, {"pixel": px, "sof": sof, "eol": eol})
            await ctx.tick().until(dut.i.ready)
            ctx.set(dut.i.valid, 0)

    async def sink(ctx):
        idle = 0
        while idle < 200:
            ready = next(go_out)
            ctx.set(dut.o.ready, ready)
            _, _, valid, p, err = await ctx.tick().sample(dut.o.valid, dut.o.payload,
                                                          dut.error)
            if err:
                errors.extend(k for k in FrameError if k in FrameError(err))
            if valid and ready:
                got.append((int(p.pixel), int(p.sof), int(p.eol)))
                idle = 0
            else:
                idle += 1

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(source, background=True)
    sim.add_testbench(sink)
    sim.run()
    return got, errors


def good(n_frames=2, seed=1):
    rng = np.random.default_rng(seed)
    frames = rng.integers(1, 256, size=(n_frames, H, W))
    return frames, [(list(map(int, f[y])), y == 0) for f in frames for y in range(H)]


def check(packets, stall):
    want_frames, want_errors = mend(packets, W, H)
    got, errors = run(packets, stall=stall, seed=3)
    n = len(want_frames)
    record_count(len(got), n * H * W)
    assert len(got) == n * H * W, f"{len(got)} beats for {n} frames"
    px = np.array([g[0] for g in got]).reshape(n, H, W)
    assert np.array_equal(px, np.array(want_frames))
    k = np.arange(n * H * W)
    assert [g[1] for g in got] == (k % (H * W) == 0).astype(int).tolist()
    assert [g[2] for g in got] == (k % W == W - 1).astype(int).tolist()
    # Strays are reported once per dropped pixel; the rest once per malformation.
    assert errors == want_errors
    record_beats(len(got))


def case(name):
    frames, pk = good(3)
    if name == "good":
        return pk
    if name == "short_line":
        pk[H + 1] = (pk[H + 1][0][:3], False)
    elif name == "long_line":
        pk[H + 2] = (pk[H + 2][0] + [7, 8, 9], False)
    elif name == "missing_tlast":
        # Two lines in one packet: the second is dropped with the first's excess, so
        # the frame is a line short and the next sof cuts it.
        pk[H + 1] = (pk[H + 1][0] + pk[H + 2][0], False)
        del pk[H + 2]
    elif name == "early_sof":
        del pk[H + 2:2 * H]                  # frame 1 keeps 2 lines
    elif name == "too_many_lines":
        pk.insert(2 * H, ([5] * W, False))   # a fifth line after frame 1
    elif name == "zero_length_frame":
        pk.insert(H, ([], True))             # a sof with no pixels: cannot be sent
        pk[H] = ([9], True)                  # the nearest AXI4-Stream has: one pixel
    elif name == "no_sof_at_start":
        pk = [([3] * W, False), ([4] * W, False)] + pk
    return pk


CASES = ["good", "short_line", "long_line", "missing_tlast", "early_sof", "too_many_lines",
         "zero_length_frame", "no_sof_at_start"]


@pytest.mark.parametrize("stall", [False, True], ids=["no-stall", "random-stall"])
@pytest.mark.parametrize("name", CASES)
def test_framer_mends(name, stall):
    check(case(name), stall)


def test_framer_one_pixel_frame_is_padded():
    """A sof on a single-pixel packet: short line, then the next sof cuts the frame."""
    got, errors = run([([9], True)] + good(1)[1], stall=False)
    record_count(len(got), 2 * H * W)
    assert len(got) == 2 * H * W
    assert got[0] == (9, 1, 0) and all(g[0] == 0 for g in got[1:H * W])
    record_beats(H * W)                # the padded frame; the second is not compared
    assert errors == [FrameError.SHORT_LINE, FrameError.EARLY_SOF]
