"""The Python driver (``tauflow.driver``): its operations against the RTL's register
block under ``amaranth.sim`` (the forest load seen on the block's write port, word by
word, and its refusals), and the memory-mapped back end over a mapped file.  The whole
core under cocotb with the driver's simulation back end is in ``tests/test_rtl_core.py``.
"""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from amaranth.sim import Simulator

from tauflow.driver import AsyncTauflow, BusError, DriverError, DriverTimeout, Tauflow
from tauflow.driver.mmio import MMIO, UIO, WINDOW
from tauflow.model import fixed
from tauflow.model.forest import ForestError
from tauflow.model.nodemem import QuantForest, write_image
from tauflow.rtl.axi_lite import OKAY, Registers
from tauflow.rtl.regmap import ADDR_WIDTH, ID, VERSION, core_map

from helpers import small_forest
from test_rtl_axi_lite import Master


class BlockBackend:
    """The driver's async back end on the amaranth.sim register block."""

    def __init__(self, m: Master):
        self.m = m

    async def read(self, offset):
        data, resp = await self.m.read(offset)
        if resp != OKAY:
            raise BusError(f"read 0x{offset:02x}: {resp}")
        return data

    async def write(self, offset, value):
        resp = await self.m.write(offset, value)
        if resp != OKAY:
            raise BusError(f"write 0x{offset:02x}: {resp}")

    async def idle(self):
        await self.m.tick()


def simulate(cfg, bench, *, watch=None):
    """Run ``bench(ctx, dut, driver)`` on the register block of ``cfg``'s map, the
    read-only words of a core of that configuration driven; ``watch(dut)`` gives
    signals whose values at each clock edge go to ``watch.seen``."""
    rmap = core_map(cfg)
    dut = Registers(rmap.regs(), addr_width=ADDR_WIDTH)

    async def tb(ctx):
        ctx.set(dut.ID, ID)
        ctx.set(dut.VERSION, rmap["VERSION"].encode(major=VERSION[0], minor=VERSION[1]))
        ctx.set(dut.FRAME_SIZE, rmap["FRAME_SIZE"].encode(width=40, height=32))
        ctx.set(dut.BUILD, rmap["BUILD"].encode(nt=cfg.nt, n_trees=cfg.n_trees, ddr=1,
                                                ttc_code_bits=cfg.fx.ttc_code_bits))
        ctx.set(dut.FOREST_STATUS, rmap["FOREST_STATUS"].encode(writable=1))
        await bench(ctx, dut, AsyncTauflow(BlockBackend(Master(ctx, dut)), cfg))

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    if watch is not None:
        sigs = watch(dut)

        async def proc(ctx):
            async for _, _, *vals in ctx.tick().sample(*sigs):
                watch.seen.append(vals)
        sim.add_process(proc)
    sim.run()


def test_probe_threshold_status_counters():
    cfg, _ = small_forest()

    async def bench(ctx, dut, drv):
        info = await drv.probe()
        assert info.id == ID and info.version == VERSION and info.frame == (40, 32)
        assert info.build["ddr"] == 1 and info.build["n_trees"] == cfg.n_trees
        assert await drv.threshold() == fixed.energy_threshold_code(cfg)
        code = await drv.set_energy_threshold(cfg.energy_threshold * 300)
        assert code == fixed.energy_threshold_code(
            cfg.replace(energy_threshold=cfg.energy_threshold * 300))
        assert await drv.threshold() == code
        assert ctx.get(dut.THRESHOLD_LO) | ctx.get(dut.THRESHOLD_HI) << 32 == code
        with pytest.raises(DriverError, match="does not fit"):
            await drv.set_threshold(1 << 60)
        ctx.set(dut.STATUS_set, core_map(cfg)["STATUS"].encode(stray=1, bus_error=1))
        await ctx.tick()
        ctx.set(dut.STATUS_set, 0)
        st = await drv.status()
        assert {k for k, v in st.items() if v} == {"stray", "bus_error"}
        await drv.clear_status("stray")
        assert {k for k, v in (await drv.status()).items() if v} == {"bus_error"}
        await drv.clear_status()
        assert not any((await drv.status()).values())
        ctx.set(dut.FRAMES_OUT, 7)
        ctx.set(dut.MALFORMED, 2)
        ctx.set(dut.BUS_ERRORS, 5)
        assert await drv.counters() == {"frames_in": 0, "frames_out": 7, "malformed": 2,
                                        "bus_errors": 5}
        with pytest.raises(DriverTimeout, match="no result frame within 3 polls"):
            await drv.wait_frame(max_polls=3)
        ctx.set(dut.ID, 0x1234)
        with pytest.raises(DriverError, match="no tauflow core: ID reads 0x00001234"):
            await drv.probe()

    simulate(cfg, bench)


def test_probe_other_configuration():
    cfg, _ = small_forest()

    async def bench(ctx, dut, drv):
        ctx.set(dut.BUILD, core_map(cfg)["BUILD"].encode(nt=cfg.nt + 2, n_trees=cfg.n_trees,
                                                         ttc_code_bits=cfg.fx.ttc_code_bits))
        with pytest.raises(DriverError, match=f"nt {cfg.nt + 2} \\(driver: {cfg.nt}\\)"):
            await drv.probe()

    simulate(cfg, bench)


@pytest.mark.parametrize("form", ["quant", "forest", "npz", "image"])
def test_load_forest(form, tmp_path):
    """Every node word reaches the block's write port (address, tree, both halves) once,
    in one write of FOREST_DATA_HI each, then one commit; from each form of forest."""
    cfg, forest = small_forest()
    qf = QuantForest.from_forest(forest, cfg)
    given = {"quant": qf, "forest": forest}.get(form)
    if form == "npz":
        given = tmp_path / "f.npz"
        forest.save(given)
    elif form == "image":
        given = write_image(qf, tmp_path / "img")
    rmap = core_map(cfg)

    def watch(dut):
        return (dut.FOREST_DATA_HI_we, dut.FOREST_ADDR, dut.FOREST_DATA_LO, dut.FOREST_DATA_HI,
                dut.FOREST_CTRL_we, dut.FOREST_CTRL)
    watch.seen = []

    async def bench(ctx, dut, drv):
        n = await drv.load_forest(given)
        await ctx.tick().repeat(3)
        assert n == sum(len(t) for t in qf.words())

    simulate(cfg, bench, watch=watch)
    seen, commits = [], []
    for we, addr, lo, hi, ctrl_we, ctrl in watch.seen:
        if we:
            a = rmap["FOREST_ADDR"].decode(addr)
            seen.append((a["tree"], a["node"], lo | hi << 32))
        if ctrl_we:
            commits.append(ctrl)
    assert seen == [(t, a, w) for t, ws in enumerate(qf.words()) for a, w in enumerate(ws)]
    assert commits == [1]


def test_load_forest_refused():
    cfg, forest = small_forest()
    qf = QuantForest.from_forest(forest, cfg)
    rmap = core_map(cfg)

    async def bench(ctx, dut, drv):
        with pytest.raises(DriverError, match=f"has 3 trees, the core {cfg.n_trees}"):
            await drv.load_forest(qf.words()[:3])
        with pytest.raises(ForestError, match="is not \\d+ bits"):
            await drv.load_forest([[1 << 60]] * cfg.n_trees)
        ctx.set(dut.FOREST_STATUS, 0)
        with pytest.raises(DriverError, match="not writable now"):
            await drv.load_forest(qf)
        ctx.set(dut.FOREST_STATUS, rmap["FOREST_STATUS"].encode(writable=1))
        ctx.set(dut.STATUS_set, rmap["STATUS"].encode(forest_dropped=1))
        with pytest.raises(DriverError, match="dropped node words"):
            await drv.load_forest(qf)
        ctx.set(dut.STATUS_set, 0)
        ctx.set(dut.FOREST_STATUS, rmap["FOREST_STATUS"].encode(writable=1, pending=1))
        with pytest.raises(DriverTimeout, match="still pending after 4 polls"):
            await drv.wait_commit(max_polls=4)

    simulate(cfg, bench)


def test_async_driver_runs_any_coroutine_backend():
    """The async front end needs only coroutines (here asyncio, no simulator)."""
    cfg, _ = small_forest()
    rmap = core_map(cfg)
    words = {r.offset: 0 for r in rmap}
    words[rmap["ID"].offset] = ID
    words[rmap["VERSION"].offset] = rmap["VERSION"].encode(major=VERSION[0])
    words[rmap["BUILD"].offset] = rmap["BUILD"].encode(
        nt=cfg.nt, n_trees=cfg.n_trees, ttc_code_bits=cfg.fx.ttc_code_bits)

    class Dict:
        async def read(self, offset):
            return words[offset]

        async def write(self, offset, value):
            words[offset] = value

    drv = AsyncTauflow(Dict(), cfg)
    assert asyncio.run(drv.probe()).build["nt"] == cfg.nt
    asyncio.run(drv.set_threshold(0x12_4567_89AB))
    assert words[rmap["THRESHOLD_HI"].offset] == 0x12
    assert words[rmap["THRESHOLD_LO"].offset] == 0x4567_89AB


def test_mmio_backend(tmp_path):
    """MMIO maps a window of a file (``/dev/mem`` on the board) at a page-unaligned base;
    the driver's writes land in the file as little-endian words at the description's
    offsets."""
    cfg, _ = small_forest()
    rmap = core_map(cfg)
    base = 0x1100
    img = np.zeros(0x2000 // 4, np.uint32)
    img[(base + rmap["ID"].offset) // 4] = ID
    img[(base + rmap["VERSION"].offset) // 4] = rmap["VERSION"].encode(major=VERSION[0])
    img[(base + rmap["BUILD"].offset) // 4] = rmap["BUILD"].encode(
        nt=cfg.nt, n_trees=cfg.n_trees, ttc_code_bits=cfg.fx.ttc_code_bits)
    path = tmp_path / "mem"
    path.write_bytes(img.tobytes())
    with MMIO(base, path=path, poll=0.0) as mm:
        drv = Tauflow(mm, cfg)
        assert drv.probe().id == ID
        drv.set_threshold(0x7_0000_0005)
        drv.clear_status()
        with pytest.raises(DriverError, match="not a word of the 256-byte window"):
            mm.read(WINDOW)
        with pytest.raises(DriverError, match="not a word"):
            mm.write(2, 0)
        with pytest.raises(DriverError, match="not 32 unsigned bits"):
            mm.write(0, 1 << 32)
        with pytest.raises(DriverTimeout):
            drv.wait_frame(max_polls=2)
    got = np.frombuffer(path.read_bytes(), np.uint32)
    assert got[(base + rmap["THRESHOLD_LO"].offset) // 4] == 5
    assert got[(base + rmap["THRESHOLD_HI"].offset) // 4] == 7
    assert got[(base + rmap["STATUS"].offset) // 4] == sum(f.mask for f in rmap["STATUS"].fields)


def test_mmio_errors(tmp_path):
    with pytest.raises(DriverError, match="cannot open .*nothing"):
        MMIO(0, path=tmp_path / "nothing")
    with pytest.raises(DriverError, match="no size of .*uio9"):
        UIO(tmp_path / "uio9")
    (tmp_path / "uio0").write_bytes(bytes(WINDOW))
    with UIO(tmp_path / "uio0", length=WINDOW) as u:
        u.write(4, 0xDEADBEEF)
        assert u.read(4) == 0xDEADBEEF


def test_interrupt_registers():
    """enable_irq / irq_pending / clear_irq / wait_irq on the block: a disabled cause is
    pending but not waited for; an enabled one ends the wait, stays until cleared."""
    cfg, _ = small_forest()
    rmap = core_map(cfg)

    async def bench(ctx, dut, drv):
        await drv.enable_irq("frame_done", "forest_committed")
        assert rmap["IRQ_ENABLE"].decode(ctx.get(dut.IRQ_ENABLE)) == {
            "frame_done": 1, "malformed": 0, "bus_error": 0, "forest_committed": 1}
        ctx.set(dut.IRQ_PENDING_set, rmap["IRQ_PENDING"].encode(malformed=1))
        await ctx.tick()
        ctx.set(dut.IRQ_PENDING_set, 0)
        assert (await drv.irq_pending())["malformed"] == 1
        with pytest.raises(DriverTimeout, match="no enabled interrupt within 2 polls"):
            await drv.wait_irq(max_polls=2)
        ctx.set(dut.IRQ_PENDING_set, rmap["IRQ_PENDING"].encode(frame_done=1))
        await ctx.tick()
        ctx.set(dut.IRQ_PENDING_set, 0)
        assert await drv.wait_irq(max_polls=2) == ["frame_done"]
        assert await drv.wait_irq(max_polls=2) == ["frame_done"]
        await drv.clear_irq("frame_done")
        assert {k for k, v in (await drv.irq_pending()).items() if v} == {"malformed"}
        await drv.clear_irq()
        assert not any((await drv.irq_pending()).values())

    simulate(cfg, bench)


@pytest.mark.parametrize("debug", [False, True])
def test_decode_results(debug):
    """Result beats packed by the beat layout decode back to the fields, as numpy arrays
    of frames, lines and pixels; signed flow fields keep their sign."""
    from amaranth.hdl import Shape

    from tauflow.driver.results import decode_results
    from tauflow.rtl.core import out_layout
    cfg, _ = small_forest()
    lay = out_layout(cfg, debug)
    rng = np.random.default_rng(1)
    n, h, w = 2, 3, 5
    want = {}
    word = np.zeros(n * h * w, dtype=object)
    for name, f in lay:
        if name == "pad":
            continue
        signed = Shape.cast(f.shape).signed
        lo, hi = (-(1 << (f.width - 1)), 1 << (f.width - 1)) if signed else (0, 1 << f.width)
        v = rng.integers(lo, hi, n * h * w)
        want[name] = v.reshape(n, h, w)
        word = word + ((v.astype(object) & ((1 << f.width) - 1)) << f.offset)
    nb = lay.size // 8
    buf = b"".join(int(x).to_bytes(nb, "little") for x in word)
    got = decode_results(buf, cfg=cfg, debug=debug, width=w, height=h)
    for name, v in want.items():
        assert np.array_equal(got[name], v.astype(bool) if name == "valid" else v), name
    assert got["seconds"].shape == (n, h, w)
    assert np.isnan(got["seconds"][got["ttc"] == fixed.INVALID(cfg)]).all()
    with pytest.raises(ValueError, match="not whole frames"):
        decode_results(buf[:-1], cfg=cfg, debug=debug, width=w, height=h)
