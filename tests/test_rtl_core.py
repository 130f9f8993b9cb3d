# amaranth: UnusedElaboratable=no
# (Amaranth reads that option on line 1 only: constructor-error tests leave components unelaborated.)
"""The IP core (rtl/core.py) end to end through its AXI ports, against the fixed model.

cocotb + Verilator with cocotbext-axi (``sim/test_core.py``): video in through
``AxiStreamSource``, results out through ``AxiStreamSink``, registers through
``AxiLiteMaster``, driven by the Python driver (``tauflow.driver``).  Looming and translating crops of a validation image, the small
configuration, under no, periodic and random pauses; every result beat compared with
``FixedModel.run`` (the packing of :func:`tauflow.rtl.core.out_layout`), the framing
(``tuser`` on the first beat of each frame, ``tlast`` closing each line), and the
status registers after the run.  A run-time threshold written through AXI4-Lite must
give the results of the model configured with that threshold.
"""

from __future__ import annotations

import numpy as np
import pytest

from tauflow.model import fixed, train
from tauflow.model.fixed import FixedModel
from tauflow.rtl.core import ID, VERSION, out_layout, registers
from tauflow.rtl.framer import FrameError
from tauflow.rtl.regmap import core_map
from tauflow.sim import runner
from tauflow.sim.stalls import STALLS, pattern

from conftest import record_beats, record_count
from helpers import (QUICK, check_tainted, core, expected_results, frames_of, got_beats, mend,
                     pack, small_forest)


def offsets(cfg, build):
    return {r.name: r.offset for r in registers(cfg, build, 1, 1)}


def run_core(cfg, forest, frames, build, *, pause="none", seed=1, threshold=None,
             debug_mask=True, threshold_cfg=None, packets=None, reset_at=None, n_out=None,
             during=None, forest_words=None, irq=None, faults=None, clear_status=None,
             irq_after=None, dut=None):
    """Stream ``frames`` (or the given ``packets``, whose mended frames ``frames`` then
    are) through the core (``dut``, or the core of ``forest`` and ``build``); returns
    the harness result, the model's expected beats for ``frames``, the core frame shape
    and the register offsets."""
    n, H, W = frames.shape
    f = build.downsample
    h, w = H // f, W // f
    if dut is None:
        dut = core(forest, cfg, w, h, build)
    off = offsets(cfg, build)
    reads = [0xFC]
    nb = out_layout(cfg, build.debug).size // 8
    ram = 0
    if build.frame_store == "ddr":
        ram = 1 << max(12, (2 * (cfg.nt - 1) * w * h - 1).bit_length())
    data = {"cfg": cfg.describe(), "frames": frames.astype(np.uint8),
            "n_out": n_out or n * h * w, "out_bytes": nb,
            "packets": packets, "reset_at": reset_at, "during": during,
            "pause": pause, "seed": seed, "threshold": threshold,
            "forest_words": forest_words, "irq": irq, "faults": faults,
            "clear_status": clear_status, "irq_after": irq_after,
            "reads": reads, "ram_bytes": ram,
            "timeout_cycles": 2000 + 200 * n * H * W}
    rdir = runner.run(dut, name=f"core-{cfg.name}-{build.name}-{w}x{h}-{build.frame_store}"
                      f"-d{int(build.debug)}-f{f}", test_module="test_core", data=data,
                      run_name=None)
    import json
    res = json.loads((rdir / "result.json").read_text())
    want, _ = expected_results(threshold_cfg or cfg, forest, fixed.downsample(frames, f),
                               build.debug)
    return res, want, (h, w), off


def check(cfg, build, res, want, shape, n):
    h, w = shape
    got = got_beats(cfg, build, res, want)
    exp = pack(cfg, build.debug, want)
    record_count(len(got), n * h * w)
    assert len(got) == n * h * w
    bad = np.flatnonzero(got != exp)
    if bad.size:
        record_beats(got.size, n_differing=bad.size)
    assert bad.size == 0, (f"{bad.size} of {got.size} result beats differ; first at beat "
                           f"{bad[0]}: 0x{got[bad[0]]:x} != 0x{exp[bad[0]]:x}")
    k = np.arange(n * h * w)
    assert res["tuser"] == (k % (h * w) == 0).astype(int).tolist()
    assert res["tlast"] == (k % w == w - 1).astype(int).tolist()
    record_beats(got.size)


#: The whole-core cocotb tests' pause patterns: random in ``make test``; none and periodic
#: (about 45 s of simulation each) in ``make regress``.
CORE_PAUSES = [s if s == "random" else pytest.param(s, marks=pytest.mark.slow) for s in STALLS]


@pytest.mark.parametrize("pause", CORE_PAUSES)
def test_core_looming(pause):
    cfg, forest = small_forest()
    frames = frames_of("looming", cfg, cfg.nt + 2, 32, 40)
    build = QUICK.replace(debug=True)
    res, want, shape, off = run_core(cfg, forest, frames, build, pause=pause, seed=3,
                                     irq=["frame_done"])
    check(cfg, build, res, want, shape, len(frames))
    # One interrupt per frame, after its last result line.
    events = res["irq_events"]
    assert [c for _, c in events] == [["frame_done"]] * len(frames)
    ends = res["line_cycles"][shape[0] - 1::shape[0]]
    assert all(e >= t for (e, _), t in zip(events, ends))
    n = len(frames)
    drv = res["driver"]
    assert drv["probe"]["id"] == ID and drv["probe"]["version"] == list(VERSION)
    assert drv["probe"]["frame"] == [40, 32]
    assert drv["probe"]["build"] == {"nt": cfg.nt, "n_trees": cfg.n_trees, "downsample": 1,
                                     "ddr": 0, "debug": 1,
                                     "ttc_code_bits": cfg.fx.ttc_code_bits}
    assert drv["counters"] == {"frames_in": n, "frames_out": n, "malformed": 0,
                               "bus_errors": 0}
    assert not any(drv["status"].values())
    assert drv["threshold"] == fixed.energy_threshold_code(cfg)
    assert res["regs"][str(0xFC)][1] == 2                       # unmapped: SLVERR
    assert want["valid"].any()


@pytest.mark.slow    # make test: the DDR store in the Verilator testbench and under bus errors
@pytest.mark.parametrize("pause", STALLS)
def test_core_ddr_frame_store(pause):
    """The external frame store: the history in cocotbext-axi's AxiRam (its channels
    paused too), the same results."""
    cfg, forest = small_forest()
    frames = frames_of("looming", cfg, cfg.nt + 2, 32, 40)
    build = QUICK.replace(name="quick-ddr", frame_store="ddr", debug=True)
    res, want, shape, off = run_core(cfg, forest, frames, build, pause=pause, seed=11)
    check(cfg, build, res, want, shape, len(frames))
    assert not any(res["driver"]["status"].values())
    assert res["driver"]["probe"]["build"]["ddr"] == 1


@pytest.mark.parametrize("op,enabled,resp", [("read", True, "slverr"),
                                             ("write", False, "decerr")],
                         ids=["read-enabled", "write-disabled"])
def test_core_frame_store_bus_error(op, enabled, resp):
    """The external frame store answers single beats in mid-frame with an error (reads:
    SLVERR in two frames, the bus-error interrupt enabled; a write: DECERR, every
    interrupt disabled): STATUS.bus_error is set, and clears when written 1;
    IRQ_PENDING.bus_error is set by each error; ``irq`` rises after each error when the
    cause is enabled (and falls when the handler clears it), stays low while it is
    disabled and rises once it is enabled; every frame still gives its result frame,
    framed as ever; every result is the model's or INVALID; the results that leave after
    an error until output frame ``n + nt - 1`` (``n`` the newest input frame begun; a
    read's words go into its own chunk's windows, a failed write's are read back by the
    next nt - 1 frames, rtl/ddr_history.py) are INVALID; and every later frame is the
    model's again, valid results included: the core streams on exactly once the faulty
    words are out of its window."""
    from tauflow.rtl.ddr_history import DdrHistory
    from tauflow.sim.faults import Fault
    cfg, forest = small_forest()
    h, w = 32, 40
    # Reads: faults in frames nt - 1 and nt, exact again from 2 nt + 1; a write: a fault
    # in frame 1, exact again from nt + 2 (below).
    frames = frames_of("looming", cfg, 2 * cfg.nt + 2 if op == "read" else cfg.nt + 3, h, w)
    n = len(frames)
    build = QUICK.replace(name="quick-ddr", frame_store="ddr", debug=True)
    dut = core(forest, cfg, w, h, build)
    axi = dut.signature.members["m_axi"].signature
    read_bytes, write_bytes = DdrHistory.bytes_per_pixel(cfg)
    per_frame = (read_bytes if op == "read" else write_bytes) * h * w // (axi.data_width // 8)
    # Reads in the first two whole windows' frames; a write in frame 1, read back by
    # frames 2 .. nt (so frame nt + 1 is exact again).
    fault_frames = [cfg.nt - 1, cfg.nt] if op == "read" else [1]
    affected = (set(fault_frames) if op == "read"
                else {f + k for f in fault_frames for k in range(1, cfg.nt)})
    beats = [f * per_frame + per_frame // 2 for f in fault_frames]
    faults = [Fault(op, resp=resp, first=b, count=1) for b in beats]
    res, want, shape, _ = run_core(cfg, forest, frames, build, pause="random", seed=14,
                                   faults=[f.spec for f in faults],
                                   irq=["bus_error"] if enabled else None,
                                   clear_status=["bus_error"],
                                   irq_after=None if enabled else ["bus_error"], dut=dut)
    hits = res["fault_hits"]
    assert [(x["op"], x["beat"], x["resp"]) for x in hits] == [(op, b, f.code)
                                                             for b, f in zip(beats, faults)]

    # Every frame in, its result frame out, framed; unaffected frames exact.
    got = got_beats(cfg, build, res, want)
    exp = pack(cfg, True, want)
    record_count(len(got), n * h * w)
    assert len(got) == n * h * w
    k = np.arange(n * h * w)
    assert res["tuser"] == (k % (h * w) == 0).astype(int).tolist()
    assert res["tlast"] == (k % w == w - 1).astype(int).tolist()
    invalid = fixed.INVALID(cfg)
    codes = np.array([int(v) & 0xFF for v in got])
    assert ((codes == invalid) | (got == exp)).all(), "a result neither the model's nor INVALID"
    # Whole result lines that left after an error, of a frame up to the error's newest
    # input frame (at most its result frame + 1, the DoG's lag) + nt - 1: INVALID.
    ends = np.array(res["line_cycles"])
    for x in hits:
        after = np.flatnonzero(np.r_[0, ends[:-1]] > x["cycle"] + 2)
        frame_of_hit = int(np.searchsorted(ends, x["cycle"])) // h
        lines = after[after // h <= frame_of_hit + cfg.nt - 1]
        assert lines.size and all((codes.reshape(-1, w)[y] == invalid).all() for y in lines)
    got, exp = got.reshape(n, h * w), exp.reshape(n, h * w)
    last = max(fault_frames) + cfg.nt        # the newest frame begun is at most one ahead
    exact = [j for j in range(n) if j not in affected and (j < min(fault_frames) or j > last)]
    for j in exact:
        assert np.array_equal(got[j], exp[j]), f"frame {j} reads no faulty word but differs"
    assert max(exact) > last, "no frame after the faulty words left the window"
    assert any((exp[j] & 0xFF != invalid).any() for j in exact if j > last)
    record_beats(len(exact) * h * w)
    drv = res["driver"]
    # BUS_ERRORS: each error response counted.
    assert drv["counters"] == {"frames_in": n, "frames_out": n, "malformed": 0,
                               "bus_errors": len(hits)}

    # STATUS: the bus error alone, cleared by writing 1.
    assert {f for f, v in drv["status"].items() if v} == {"bus_error"}
    assert not any(drv["status_cleared"].values())

    # The interrupt.
    during = [e for e in res["irq_edges"] if e[0] < res["end_cycle"]]
    if enabled:
        # Rises after each error and falls once the handler has cleared the cause.
        assert [v for _, v in during] == [1, 0] * len(hits), res["irq_edges"]
        assert all(rise > x["cycle"] for (rise, _), x in zip(during[::2], hits))
        assert [c for _, c in res["irq_events"]] == [["bus_error"]] * len(hits)
        assert not drv["irq_pending"]["bus_error"]
    else:
        # Pending, but irq low until the cause is enabled; clearing it drops irq.
        assert during == [], res["irq_edges"]
        assert drv["irq_pending"]["bus_error"] == 1
        on, off, pending = drv["irq_after"]
        assert (on, off) == (1, 0)
        assert pending["bus_error"] == 0


def test_core_translation_threshold():
    """A threshold written through AXI4-Lite takes effect (the model with that threshold
    gives the same results, and they differ from the default threshold's)."""
    cfg, forest = small_forest()
    frames = frames_of("translation", cfg, cfg.nt + 1, 32, 40)
    cfg2 = cfg.replace(energy_threshold=cfg.energy_threshold * 300)
    code = fixed.energy_threshold_code(cfg2)
    build = QUICK.replace(debug=True)
    res, want, shape, _ = run_core(cfg, forest, frames, build, pause="random", seed=5,
                                   threshold=code, threshold_cfg=cfg2)
    check(cfg, build, res, want, shape, len(frames))
    assert res["driver"]["threshold"] == code
    base, _ = expected_results(cfg, forest, frames, False)
    assert not np.array_equal(base["ttc"], want["ttc"]), "threshold change changed nothing"


def test_core_register_map_documented():
    cfg, _ = small_forest()
    from tauflow.rtl.axi_lite import register_map
    text = register_map(registers(cfg, QUICK, 40, 32))
    for r in registers(cfg, QUICK, 40, 32):
        assert r.name in text
    assert VERSION[0] == 0


def test_core_lint():
    cfg, forest = small_forest()
    runner.lint(core(forest, cfg, 40, 32, QUICK.replace(debug=True)), name="core-quick")


def core_exe(cfg, forest, build, w, h, name):
    dut = core(forest, cfg, w, h, build)
    return runner.build_core_exe(dut, name=name)


@pytest.mark.parametrize("seed,stall", [(None, None), (7, None),
                                        pytest.param(7, pattern("periodic"),
                                                     marks=pytest.mark.slow)],
                         ids=["no-stall", "random-stall", "periodic-stall"])
def test_core_verilator_testbench(seed, stall):
    """The Verilator-only testbench (``sim/tb_core.cpp``, behind the long regression and
    the report's throughput) gives the same beats the model does, without stalls, with
    its default ``random:p=0.25`` and with a named pattern of :mod:`tauflow.sim.stalls`;
    on the production build (no debug fields in the result beats: the only test of
    that layout in ``make test``, the cocotb ones all use the debug build)."""
    cfg, forest = small_forest()
    build = QUICK
    frames = frames_of("looming", cfg, cfg.nt + 2, 32, 40)
    exe = core_exe(cfg, forest, build, 40, 32, "core-exe-small-quick")
    n = len(frames)
    res = runner.run_core_exe(exe, frames, n * 40 * 32, seed=seed, stall=stall,
                              run_name=f"s{seed}-{stall and stall.kind}")
    want, _ = expected_results(cfg, forest, frames, True)
    check(cfg, build, {"beats": [f"{int(v):x}" for v in res.tdata],
                       "tuser": res.tuser.astype(int).tolist(),
                       "tlast": res.tlast.astype(int).tolist()}, want, (32, 40), n)
    assert len(res.figures["out_sof"]) == n and res.latency > 0


def test_core_verilator_testbench_c_driver():
    """The C driver (driver/c/) linked into the Verilator-only testbench through its
    register-access shim (``sim/tb_driver.cpp``): after reset it probes the core, sets a
    threshold and loads a forest that is not the one the core was built with, into the
    inactive bank, and commits it; the results are that forest's and threshold's, bit
    for bit the fixed-point model's, and not the built-in forest's."""
    from tauflow.tools import regs as regs_files
    cfg, forest = small_forest()
    forest_b = train.train_forest(cfg, seed=5, jobs=1, progress=False)
    cfg2 = cfg.replace(energy_threshold=cfg.energy_threshold * 300)
    build = QUICK.replace(debug=True)
    h, w = 32, 40
    frames = frames_of("looming", cfg, cfg.nt + 2, h, w)
    header = regs_files.export(runner.BUILD / f"regs-{cfg.name}", core_map(cfg))["c"].parent
    dut = core(forest, cfg, w, h, build)
    exe = runner.build_core_exe(dut, name="core-exe-small-quick-cdriver", driver=header)
    n = len(frames)
    res = runner.run_core_exe(exe, frames, n * h * w, seed=7, run_name="forest-b",
                              forest=FixedModel(cfg, forest_b).qforest.words(),
                              threshold=fixed.energy_threshold_code(cfg2))
    want, _ = expected_results(cfg2, forest_b, frames, True)
    check(cfg, build, {"beats": [f"{int(v):x}" for v in res.tdata],
                       "tuser": res.tuser.astype(int).tolist(),
                       "tlast": res.tlast.astype(int).tolist()}, want, (h, w), n)
    base, _ = expected_results(cfg, forest, frames, True)
    assert not np.array_equal(pack(cfg, True, base), pack(cfg, True, want))


#: The fast build's form on the small configuration: the spatial stage in four folded
#: lanes (``spatial_cycles`` below ``ns``: 2.75 cycles/pixel), three forest lanes of two
#: walkers, one node-memory bank, the DDR frame store.
QUICK_FAST = QUICK.replace(name="quick-fast", spatial_cycles=3, walkers=2, lanes=3,
                           forest_banks=1, frame_store="ddr", debug=True)


@pytest.mark.parametrize("seed", [pytest.param(None, marks=pytest.mark.slow), 7],
                         ids=["no-stall", "random-stall"])
def test_core_verilator_testbench_fast_form(seed):
    """The core with the fast build's spatial lanes and forest lanes, in the
    Verilator-only testbench: the same beats the model gives."""
    cfg, forest = small_forest()
    frames = frames_of("looming", cfg, cfg.nt + 2, 32, 40)
    exe = core_exe(cfg, forest, QUICK_FAST, 40, 32, "core-exe-small-quick-fast")
    n = len(frames)
    res = runner.run_core_exe(exe, frames, n * 40 * 32, seed=seed, run_name=f"s{seed}")
    want, _ = expected_results(cfg, forest, frames, True)
    check(cfg, QUICK_FAST, {"beats": [f"{int(v):x}" for v in res.tdata],
                            "tuser": res.tuser.astype(int).tolist(),
                            "tlast": res.tlast.astype(int).tolist()}, want, (32, 40), n)
    assert len(res.figures["out_sof"]) == n and res.latency > 0


@pytest.mark.parametrize("seed", [None, 7], ids=["no-stall", "random-stall"])
def test_core_verilator_testbench_ddr(seed):
    """The DDR frame-store build in the Verilator-only testbench, with its AXI4 memory
    model behind ``m_axi`` (seeded: stalls and response delays on the memory channels
    too): the same beats the model gives, the history exactly in its region of memory,
    one write burst per chunk."""
    from tauflow.rtl.ddr_history import DdrHistory
    cfg, forest = small_forest()
    build = QUICK.replace(name="quick-ddr", frame_store="ddr", debug=True)
    h, w = 32, 40
    frames = frames_of("looming", cfg, cfg.nt + 2, h, w)
    exe = core_exe(cfg, forest, build, w, h, "core-exe-small-quick-ddr")
    n = len(frames)
    res = runner.run_core_exe(exe, frames, n * h * w, seed=seed, run_name=f"s{seed}")
    want, _ = expected_results(cfg, forest, frames, True)
    check(cfg, build, {"beats": [f"{int(v):x}" for v in res.tdata],
                       "tuser": res.tuser.astype(int).tolist(),
                       "tlast": res.tlast.astype(int).tolist()}, want, (h, w), n)
    assert len(res.figures["out_sof"]) == n and res.latency > 0
    fig = res.figures
    assert fig["mem_lo"] == 0
    assert fig["mem_hi"] == DdrHistory.memory_bytes(cfg=cfg, width=w, height=h)
    chunks = n * h * w // 16                  # the pipeline's DdrHistory: 16-pixel bursts
    assert fig["mem_wr"] == chunks
    assert fig["mem_rd"] % (cfg.nt - 1) == 0 and fig["mem_rd"] >= chunks * (cfg.nt - 1)


@pytest.mark.parametrize("seed", [None, 7], ids=["no-stall", "random-stall"])
def test_core_verilator_testbench_faults(seed):
    """The Verilator-only testbench's malformed input (``--flags``) and memory errors
    (``--fault``, the rules of :mod:`tauflow.sim.faults`; the soak mixes both in at
    random): a short line in frame 2, a DECERR on one write beat of frame 1 and a SLVERR
    on one read beat of frame ``nt + 4``.  Exactly those beats are hit; one result frame
    per frame begun; every result the model's (on the mended frames) or INVALID; every
    frame whose window holds neither the malformed frame nor a faulty word exact."""
    from tauflow.rtl.ddr_history import DdrHistory
    from tauflow.sim.faults import Fault
    cfg, forest = small_forest()
    build = QUICK.replace(name="quick-ddr", frame_store="ddr", debug=True)
    h, w = 32, 40
    src = frames_of("looming", cfg, 2 * cfg.nt + 8, h, w)
    packets = [(f[y], y == 0) for f in src for y in range(h)]
    packets[2 * h + 5] = (packets[2 * h + 5][0][:w - 9], False)
    frames, errors = mend(packets, w, h)
    frames = np.array(frames)
    n = len(frames)
    dut = core(forest, cfg, w, h, build)
    bus = dut.signature.members["m_axi"].signature.data_width // 8
    # (the executable from this core: a Core built and never elaborated would warn)
    exe = runner.build_core_exe(dut, name="core-exe-small-quick-ddr")
    rd, wr = (b * h * w // bus for b in DdrHistory.bytes_per_pixel(cfg))
    beats = {"write": wr + wr // 2, "read": (cfg.nt + 4) * rd + rd // 2}
    faults = [Fault("write", resp="decerr", first=beats["write"], count=1),
              Fault("read", first=beats["read"], count=1)]
    res = runner.run_core_exe(exe, None, n * h * w, seed=seed, run_name=f"faults-s{seed}",
                              packets=packets, size=(w, h), faults=faults)
    hits = res.figures["fault_hits"]
    assert sorted((x["op"], x["beat"], x["resp"]) for x in hits) == [
        ("read", beats["read"], 2), ("write", beats["write"], 3)]
    assert errors == [FrameError.SHORT_LINE]
    want, _ = expected_results(cfg, forest, frames, True)
    clean, _ = check_tainted(cfg, build, res, want, (h, w), [2], hits)
    assert clean[-1] == n - 1 and len(clean) >= 4


def test_core_malformed_frames():
    """Malformed frames in a stream (a short line, stray pixels after a frame, a frame cut
    short by an early sof, a line whose tlast is missing): one result frame per frame
    begun, the status flags and counters, results invalid while the window holds a
    malformed frame (otherwise equal to the model's on the mended frames), and exact
    again from the first whole well-formed window on."""
    cfg, forest = small_forest()
    h, w = 32, 40
    src = frames_of("looming", cfg, cfg.nt + 8, h, w)
    packets = [([int(v) for v in f[y]], y == 0) for f in src for y in range(h)]
    bad = {1: "short", 3: "stray", 4: "early", 6: "tlast"}
    for fi in sorted(bad, reverse=True):
        k = fi * h
        if bad[fi] == "short":
            packets[k + 5] = (packets[k + 5][0][:w - 7], False)
        elif bad[fi] == "stray":
            packets.insert(k + h, ([17] * 5, False))
        elif bad[fi] == "early":
            del packets[k + 20:k + h]
        elif bad[fi] == "tlast":
            packets[k + 9] = (packets[k + 9][0] + packets[k + 10][0], False)
            del packets[k + 10]
    frames, errors = mend(packets, w, h)
    frames = np.array(frames)
    n = len(frames)
    build = QUICK.replace(debug=True)
    res, want, shape, off = run_core(cfg, forest, frames, build, pause="random", seed=9,
                                     packets=packets, irq=["malformed", "frame_done"])
    got = np.array([int(x, 16) for x in res["beats"]], dtype=object).reshape(n, h * w)
    exp = pack(cfg, True, want).reshape(n, h * w)
    invalid = fixed.INVALID(cfg)
    last_bad = max(bad)
    exact = 0                        # beats of the frames compared whole with the model
    for j in range(n):
        codes = np.array([int(v) & 0xFF for v in got[j]])     # code and valid bit
        if j < cfg.nt - 1:
            # No whole window yet (flow and divergence are don't-care): all invalid.
            assert (codes == invalid).all(), f"frame {j}: valid before the first window"
        elif any(b < j <= b + cfg.nt - 1 for b in bad):
            # Every result of a later frame whose window holds a malformed one leaves
            # after the malformation was seen: all invalid.
            assert (codes == invalid).all(), f"frame {j}: valid results from a bad window"
        elif j in bad:
            # The malformed frame itself: results before the error was seen stand.
            ok = (codes == invalid) | (got[j] == exp[j])
            assert ok.all(), f"frame {j}: a result neither invalid nor the model's"
        else:
            assert np.array_equal(got[j], exp[j]), f"frame {j} differs"
            exact += got[j].size
    assert any((exp[j] & 0xFF != invalid).any() for j in range(last_bad + 1, n)
               if any(b < j <= b + cfg.nt - 1 for b in bad)), "the invalid rule was not tested"
    record_beats(exact)
    assert n >= last_bad + cfg.nt + 2
    from tauflow.rtl.framer import FrameError as E
    drv = res["driver"]
    assert drv["counters"] == {"frames_in": n, "frames_out": n, "malformed": len(errors),
                               "bus_errors": 0}
    assert drv["status"] == ({e.name.lower(): 1 for e in E}
                             | {"bus_error": 0, "forest_dropped": 0})
    events = [c for _, c in res["irq_events"]]
    assert sum("frame_done" in c for c in events) == n
    # Each malformed frame interrupts (malformations close together may share one).
    assert len(bad) <= sum("malformed" in c for c in events) <= len(errors)


def test_core_reset_mid_frame():
    """Reset in the middle of a frame: afterwards the core behaves as from power-up."""
    cfg, forest = small_forest()
    h, w = 32, 40
    before = frames_of("translation", cfg, 3, h, w)
    after = frames_of("looming", cfg, cfg.nt + 1, h, w)
    pk = [([int(v) for v in f[y]], y == 0) for f in (*before, *after) for y in range(h)]
    cut = 2 * h + 13                                  # 13 lines into the third frame
    pk = pk[:cut] + pk[3 * h:]
    res, want, shape, off = run_core(cfg, forest, after, QUICK.replace(debug=True),
                                     pause="periodic", packets=pk, reset_at=cut)
    check(cfg, QUICK.replace(debug=True), res, want, shape, len(after))
    assert res["driver"]["counters"]["frames_in"] == len(after)


def switch_point(cfg, res, old: dict, new: dict, n: int) -> tuple[int, list[str]]:
    """Classify each whole-window frame of ``res`` as the ``old`` or the ``new``
    settings' model results ("both" where they agree); assert every frame is one of the
    two and that old never follows new; return the first new frame and the classes."""
    got = np.array([int(x, 16) for x in res["beats"]], dtype=object).reshape(n, -1)
    e_old = pack(cfg, True, old).reshape(n, -1)
    e_new = pack(cfg, True, new).reshape(n, -1)
    which = []
    for j in range(cfg.nt - 1, n):
        is_old, is_new = np.array_equal(got[j], e_old[j]), np.array_equal(got[j], e_new[j])
        assert is_old or is_new, f"frame {j} is neither setting's: split within a frame"
        which.append("both" if is_old and is_new else "old" if is_old else "new")
    assert "new" in which, "the new setting never took effect"
    first = cfg.nt - 1 + which.index("new")
    assert "old" not in which[first - cfg.nt + 1:], "old results after new ones"
    record_beats(got[cfg.nt - 1:].size)     # each beat equal to one setting's model
    return first, which


def test_core_threshold_changes_at_a_frame_boundary():
    """A threshold written while the video streams changes the results from one frame
    on, never within a frame: every frame equals either the old threshold's model or the
    new one's, old before new, and the switch comes at the frame after the write.

    The write comes three quarters into input frame ``nt + 1``: the feature stage, which
    trails the input by at least ``dog_size // 2 + ns // 2`` lines, is then inside that
    frame, past its first pixel and before the rows whose flow the frame's valid results
    use, and the new threshold (every pixel below it) changes those results.  A core that
    switched at once would give frame ``nt + 1`` neither setting's results (or the new
    one's, a frame early)."""
    cfg, forest = small_forest()
    h, w = 32, 40
    frames = frames_of("translation", cfg, cfg.nt + 5, h, w)
    cfg2 = cfg.replace(energy_threshold=cfg.energy_threshold * 300)
    code = fixed.energy_threshold_code(cfg2)
    k_write = (cfg.nt + 1) * h + 3 * h // 4              # late in frame nt + 1
    assert (k_write % h) - (cfg.dog_size // 2 + cfg.ns // 2) > 0
    during = [[k_write, "threshold", 0, code]]
    build = QUICK.replace(debug=True)
    res, old, shape, _ = run_core(cfg, forest, frames, build, pause="random", seed=6,
                                  during=during)
    new, _ = expected_results(cfg2, forest, frames, True)
    e_old, e_new = (pack(cfg, True, x).reshape(len(frames), -1) for x in (old, new))
    assert not np.array_equal(e_old[cfg.nt + 1], e_new[cfg.nt + 1]), \
        "the new threshold should change the results of the frame it is written in"
    k, which = switch_point(cfg, res, old, new, len(frames))
    assert k == cfg.nt + 2, f"switch at frame {k} ({which})"


def test_core_register_traffic_while_streaming():
    """Random register traffic during the video (reads everywhere, writes to read-only
    and unmapped addresses, status clears, node address and low data words without the
    committing high word) changes no result."""
    import random
    cfg, forest = small_forest()
    frames = frames_of("looming", cfg, cfg.nt + 1, 32, 40)
    off = offsets(cfg, QUICK)
    rng = random.Random(4)
    gap = max(off.values()) + 4                       # the first unmapped word
    harmless_w = [off[k] for k in ("ID", "VERSION", "FRAME_SIZE", "BUILD", "FRAMES_IN",
                                   "FRAMES_OUT", "MALFORMED", "STATUS", "FOREST_ADDR",
                                   "FOREST_DATA_LO", "IRQ_ENABLE", "IRQ_PENDING", "BUS_ERRORS")
                  ] + [gap, 0x80, 0xFC]
    every = sorted(off.values()) + [gap, 0xFC]
    during = []
    for k in range(0, len(frames) * 32, 3):
        if rng.random() < 0.5:
            during.append([k, "r", rng.choice(every), 0])
        else:
            during.append([k, "w", rng.choice(harmless_w), rng.getrandbits(32)])
    res, want, shape, _ = run_core(cfg, forest, frames, QUICK.replace(debug=True),
                                   pause="random", seed=8, during=during)
    check(cfg, QUICK.replace(debug=True), res, want, shape, len(frames))
    mapped = set(off.values())
    for op, o, resp in res["resps"]:
        assert resp == (0 if o in mapped else 2), (op, hex(o), resp)
    assert len(res["resps"]) == len(during)


@pytest.mark.slow
def test_core_long_backpressure():
    """The result sink stalls for thousands of cycles at a time (input and external
    memory paused at random too): nothing lost, duplicated or reordered; the input is
    held off, not dropped."""
    cfg, forest = small_forest()
    frames = frames_of("looming", cfg, cfg.nt + 1, 32, 40)
    build = QUICK.replace(name="quick-ddr", frame_store="ddr", debug=True)
    res, want, shape, off = run_core(cfg, forest, frames, build, pause="long", seed=12)
    check(cfg, build, res, want, shape, len(frames))
    assert res["driver"]["counters"]["frames_in"] == len(frames)
    assert not any(res["driver"]["status"].values())


@pytest.mark.slow
def test_core_memory_silent_for_long():
    """The external memory stops answering for 10,000 to 20,000 cycles at a time, on
    every channel at once (the video paused at random): the core waits, holding the input off,
    and every result is the model's, nothing lost, duplicated or reordered; no error is
    reported (AXI4 has no timeout) and none counted."""
    cfg, forest = small_forest()
    frames = frames_of("looming", cfg, cfg.nt + 1, 32, 40)
    build = QUICK.replace(name="quick-ddr", frame_store="ddr", debug=True)
    res, want, shape, off = run_core(cfg, forest, frames, build, pause="silent-memory",
                                     seed=15)
    check(cfg, build, res, want, shape, len(frames))
    drv = res["driver"]
    assert drv["counters"] == {"frames_in": len(frames), "frames_out": len(frames),
                               "malformed": 0, "bus_errors": 0}
    assert not any(drv["status"].values())
    # The silences did stall the results: result lines (40 pixels, a few hundred cycles
    # apart when the memory answers) at least 5,000 cycles apart somewhere.
    assert np.diff(res["line_cycles"]).max() > 5000


def test_core_forest_rewritten_while_streaming():
    """A new forest written through AXI4-Lite while the video streams (into the inactive
    bank), then committed: the results switch from the old forest's to the new one's at
    a frame boundary, never within a frame, at the first frame after the commit.

    The load starts half-way through input frame ``nt + 1``, when that frame's first
    pixel has entered the forest stage (it trails the input by more than
    ``dog_size // 2 + ns // 2`` lines), and the commit lands inside that frame: the
    switch is at frame ``nt + 2``.  The two forests differ on every frame, that one
    included, so a core that flipped banks at the next pixel after the commit would give
    frame ``nt + 1`` mixed results (or the new forest's, a frame early)."""
    cfg, forest = small_forest()
    forest_b = train.train_forest(cfg, seed=5, jobs=1, progress=False)
    qb = FixedModel(cfg, forest_b).qforest
    h, w = 32, 40
    frames = frames_of("looming", cfg, cfg.nt + 5, h, w)
    k = (cfg.nt + 1) * h + h // 2                     # half-way through frame nt + 1
    build = QUICK.replace(debug=True)
    res, old, shape, _ = run_core(cfg, forest, frames, build, pause="random", seed=13,
                                  during=[[k, "forest", 0, 0]], forest_words=qb.words(),
                                  irq=["forest_committed"])
    new, _ = expected_results(cfg, forest_b, frames, True)
    first, which = switch_point(cfg, res, old, new, len(frames))
    assert "both" not in which, "the two forests should differ on every frame"
    assert first == cfg.nt + 2, f"switch at frame {first} ({which})"
    status = res["driver"]["status"]
    assert not any(status.values()), f"STATUS {status}"
    fs = res["driver"]["forest_status"]
    assert (fs["pending"], fs["bank"], fs["overrun"]) == (0, 1, 0)
    assert [c for _, c in res["irq_events"]] == [["forest_committed"]]


@pytest.mark.parametrize("gauss_first", [False, True], ids=["temporal-first", "gauss-first"])
def test_core_probe_grid_verilator_testbench(gauss_first):
    """The core at stride 2 (``Config.stride``) in the Verilator-only testbench, DDR
    frame store, random stalls on every port: one result beat per probe-grid point
    (28x22 for 56x44 camera pixels), framed on the grid, bit for bit the model's.  Gauss
    first (``Build.gauss_first``) the history holds each channel's Gauss words in the
    grid stage's order (:func:`~tauflow.rtl.gauss_first.combined_order`)."""
    cfg, forest = small_forest()
    build = QUICK.replace(name="quick-ddr", frame_store="ddr", debug=True, stride=2,
                          gauss_first=gauss_first)
    cfg = build.config(cfg)
    h, w = 44, 56
    frames = frames_of("looming", cfg, cfg.nt + 2, h, w)
    exe = core_exe(cfg, forest, build, w, h,
                   "core-exe-small-quick-ddr-s2" + ("-gf" if gauss_first else ""))
    n = len(frames)
    res = runner.run_core_exe(exe, frames, n * 22 * 28, seed=5, run_name="s5")
    want, _ = expected_results(cfg, forest, frames, True)
    assert want["valid"].any()
    check(cfg, build, {"beats": [f"{int(v):x}" for v in res.tdata],
                       "tuser": res.tuser.astype(int).tolist(),
                       "tlast": res.tlast.astype(int).tolist()}, want, (22, 28), n)
    assert len(res.figures["out_sof"]) == n
