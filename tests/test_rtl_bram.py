"""The banked line memory (rtl/bram.py): its layout on 7-series block RAM ports, and its
read contract (two enabled cycles, old word on a read of the word being written, ``en``
low holds) against a list, under random writes, reads and enables."""

from __future__ import annotations

import numpy as np
import pytest
from amaranth.sim import Simulator

from tauflow.rtl.bram import BankedMemory, slices


def test_slices():
    # full 72-bit slices of 512 words while more than 36 bits remain, then the rest at
    # the deepest port that holds it
    assert slices(221, 6560) == [(72, 512)] * 3 + [(5, 4096)]
    assert slices(204, 6560) == [(72, 512)] * 2 + [(60, 512)]
    assert slices(40, 600) == [(40, 512)]
    assert slices(13, 5000) == [(13, 2048)]
    assert slices(1, 40000) == [(1, 32768)]
    assert slices(300, 512) == [(300, 512)]          # one block deep: not cut
    assert sum(b for b, _ in slices(221, 6560)) == 221


@pytest.mark.parametrize("width,depth", [(40, 1100), (77, 1500), (13, 700), (40, 513)])
def test_banked_memory_reads(width, depth):
    dut = BankedMemory(width=width, depth=depth)
    assert dut.banks == sum(-(-depth // d) for _, d in slices(width, depth))
    rng = np.random.default_rng(width)
    n = 6000
    # addresses clustered at the banks' edges as well as spread over the memory
    edges = np.array([k * d + o for _, d in slices(width, depth)
                      for k in range(1, -(-depth // d)) for o in (-1, 0)], dtype=np.int64)
    pick = lambda: int(rng.choice(edges)) if len(edges) and rng.random() < 0.3 \
        else int(rng.integers(0, depth))
    ops = [(pick(), int.from_bytes(rng.bytes(16), 'little') % (1 << width) if rng.random() < 0.6 else None,
            pick(), rng.random() < 0.8) for _ in range(n)]
    model = [0] * depth
    want, got, held = [], [], []

    async def tb(ctx):
        issued = []          # the word each enabled read finds (before that cycle's write)
        for w_addr, w_data, r_addr, en in ops:
            ctx.set(dut.w_addr, w_addr)
            ctx.set(dut.w_data, w_data or 0)
            ctx.set(dut.w_en, w_data is not None)
            ctx.set(dut.r_addr, r_addr)
            ctx.set(dut.en, en)
            before = ctx.get(dut.r_data)
            if en:
                issued.append(model[r_addr])
            await ctx.tick()
            if w_data is not None:
                model[w_addr] = w_data
            if en and len(issued) >= 2:
                got.append(ctx.get(dut.r_data))
                want.append(issued[-2])
            elif not en:
                held.append(ctx.get(dut.r_data) == before)

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    assert len(got) == len(want) > n // 2
    assert got == want
    assert len(held) > n // 10 and all(held)


@pytest.mark.parametrize("width,depth", [(13, 1296), (9, 6)])
def test_registered_queue(width, depth):
    """rtl/streams.py's RegisteredQueue (a queue on the banked memory) against a list:
    every beat out once, in order, under random writes and reads; full at ``depth``
    stored words; a beat a cycle through it with both sides always ready; a beat into
    the empty queue readable 4 cycles later; ``level`` the beats it holds."""
    from collections import deque

    from tauflow.rtl.streams import RegisteredQueue
    dut = RegisteredQueue(width=width, depth=depth)
    rng = np.random.default_rng(depth)
    n = 4 * depth + 3000
    sent, got, levels = deque(), [], []
    stats = {"full": 0, "burst": 0, "latency": None}

    async def tb(ctx):
        ctx.set(dut.w_data, 5)
        ctx.set(dut.w_en, 1)
        await ctx.tick()                         # one beat into the empty queue
        ctx.set(dut.w_en, 0)
        sent.append(5)
        for t in range(1, 10):
            if ctx.get(dut.r_rdy):
                stats["latency"] = t
                break
            await ctx.tick()
        v = 0
        for k in range(n):
            # phases: fill it (no reads), drain it, then random, then both always ready
            phase = k * 4 // n
            w = rng.random() < (1.0 if phase in (0, 3) else 0.0 if phase == 1 else 0.6)
            r = rng.random() < (0.0 if phase == 0 else 1.0 if phase in (1, 3) else 0.5)
            v = (v + 1) % (1 << width)
            ctx.set(dut.w_data, v)
            ctx.set(dut.w_en, w)
            ctx.set(dut.r_en, r)
            w_ok, r_ok = ctx.get(dut.w_rdy), ctx.get(dut.r_rdy)
            levels.append((ctx.get(dut.level), len(sent)))
            if w and not w_ok:
                stats["full"] += 1
            if r and r_ok:
                got.append((ctx.get(dut.r_data), sent.popleft()))
                if phase == 3 and w and w_ok:
                    stats["burst"] += 1
            if w and w_ok:
                sent.append(v)
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    assert stats["latency"] == 4
    assert len(got) > n // 4 and all(a == b for a, b in got)
    assert all(lv == held for lv, held in levels)
    assert max(held for _, held in levels) >= depth and stats["full"] > 0
    assert stats["burst"] >= n // 4 - 2 * depth - 10     # a beat a cycle, both ready


def test_registered_queue_lint():
    from tauflow.rtl.streams import RegisteredQueue
    from tauflow.sim import runner
    runner.lint(RegisteredQueue(width=13, depth=1296), name="registered-queue")
