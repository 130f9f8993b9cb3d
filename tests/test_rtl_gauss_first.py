# amaranth: UnusedElaboratable=no
# (Amaranth reads that option on line 1 only: constructor-error tests leave components unelaborated.)
"""The Gauss-first grid stage (rtl/gauss_first.py) against the fixed-point model, bit for
bit: :class:`GaussSplit` against :func:`tauflow.model.fixed.gauss_dog` in
:func:`combined_order`, :class:`GridGabor` against
:func:`tauflow.model.fixed.gabor_energy`, under the three stall patterns."""

import gc

import numpy as np
import pytest
from amaranth.hdl import Fragment

from tauflow.model import fixed
from tauflow.model.config import Fmt, small_config
from tauflow.rtl.gauss_first import H, V, GaussSplit, GridGabor, check_grid, combined_order

import rtl_bench
from conftest import record_beats
from rtl_bench import REGRESS_ONLY, STALLS


def grid_config(**changes):
    cfg = small_config(stride=2, **changes)
    return cfg.replace(fx=cfg.fx.replace(gauss_first=True))


def test_combined_order_is_every_word_once():
    cfg = grid_config()
    for w, h in ((8, 6), (12, 10), (6, 4), (10, 16)):
        o = combined_order(cfg, w, h)
        assert len(o) == w * h                       # a frame of the history's size
        v, hz = o[o[:, 0] == V], o[o[:, 0] == H]
        assert sorted(map(tuple, v[:, 1:])) == [(y, x) for y in range(h) for x in range(0, w, 2)]
        assert sorted(map(tuple, hz[:, 1:])) == [(y, x) for y in range(0, h, 2) for x in range(w)]
        # each channel in raster order, and no horizontal row before the DoG row that
        # completes it (row t + r) has begun
        for part in (v, hz):
            assert np.all(np.diff(part[:, 1] * w + part[:, 2]) > 0)
        r = cfg.ns // 2
        first_v_row = {}
        for n, (c, y, x) in enumerate(o):
            if c == V:
                first_v_row.setdefault(y, n)
        for n, (c, y, x) in enumerate(o):
            if c == H and y + r < h:
                assert n > first_v_row[y + r]


def test_rules():
    with pytest.raises(ValueError, match="gauss_first and stride 2"):
        check_grid(small_config(stride=2), 8, 6)
    with pytest.raises(ValueError, match="even frame"):
        check_grid(grid_config(), 9, 6)
    cfg = grid_config()
    with pytest.raises(ValueError, match="gauss_dog must be the DoG format"):
        check_grid(cfg.replace(fx=cfg.fx.replace(gauss_dog=Fmt(14, 6))), 8, 6)
    # Amaranth reports unused components only once something has been elaborated.
    Fragment.get(GaussSplit(cfg=cfg, width=8, height=6), None)
    with pytest.raises(ValueError, match="two outputs a lane a line"):
        GaussSplit(cfg=cfg, width=6, height=6, x_lanes=3)
    with pytest.raises(ValueError, match="closer than ns - 1"):
        GaussSplit(cfg=cfg, width=32, height=6, x_lanes=4)
    with pytest.raises(ValueError, match="closer than ns - 1"):
        GridGabor(cfg=cfg, width=32, height=6, lanes=4)
    # A lane built before a rule failed would warn that it was never used, here (the
    # collection runs inside this test, and its warnings are errors) rather than in
    # whichever test the collector happens to run in.
    gc.collect()


def _dog_beats(cfg, n, h, w, seed):
    rng = np.random.default_rng(seed)
    d = cfg.fx.dog
    frames = rng.integers(d.min, d.max + 1, (n, h, w))
    frames[0, : h // 2, : w // 2] = d.max                # saturating corner
    beats = [{"dog": int(v), "sof": int(k % (w * h) == 0), "eol": int(k % w == w - 1)}
             for k, v in enumerate(frames.reshape(-1))]
    return frames, beats


def _combined(cfg, gx, gy, w, h):
    """Words of one frame's channel arrays (``gx`` (H, W/2), ``gy`` (H/2, W)) in order."""
    return [int(gx[y, x // 2] if c == V else gy[y // 2, x])
            for c, y, x in combined_order(cfg, w, h)]


#: Every stall pattern on the smallest case, random stalls on the others (the rest in
#: ``make regress``).
def _cases(sizes):
    out = []
    for k, size in enumerate(sizes):
        for stall in STALLS:
            quick = stall == "random" or (k == 0 and stall not in REGRESS_ONLY)
            marks = () if quick else pytest.mark.slow
            out.append(pytest.param(*size, stall, marks=marks))
    return out


@pytest.mark.parametrize("w,h,xl,yl,stall", _cases([(8, 6, 1, 1), (12, 10, 2, 3),
                                                     (24, 12, 3, 2)]))
def test_gauss_split(stall, w, h, xl, yl):
    cfg = grid_config()
    frames, beats = _dog_beats(cfg, 3, h, w, seed=w + h + xl)
    dut = GaussSplit(cfg=cfg, width=w, height=h, x_lanes=xl, y_lanes=yl)
    got, _ = rtl_bench.run_stream(dut, beats, len(beats), stall_in=stall, stall_out=stall,
                                  seed=5, drain=300)
    rows, cols = np.arange(0, h, 2), np.arange(0, w, 2)
    want = []
    for d in frames:
        want += _combined(cfg, fixed.gauss_dog(d, cfg, "x", cols),
                          fixed.gauss_dog(d, cfg, "y", rows), w, h)
    record_beats(len(want), n_differing=sum(g["dog"] != v for g, v in zip(got, want)))
    assert [g["dog"] for g in got] == want
    assert [g["sof"] for g in got] == [b["sof"] for b in beats]
    assert [g["eol"] for g in got] == [b["eol"] for b in beats]


def test_gauss_split_throughput():
    """No stalls: about the slower filter's cycles per pixel (``ns / (2 lanes)``)."""
    cfg = grid_config()
    w, h, xl, yl = 16, 12, 2, 2
    frames, beats = _dog_beats(cfg, 4, h, w, seed=9)
    dut = GaussSplit(cfg=cfg, width=w, height=h, x_lanes=xl, y_lanes=yl)
    rtl_bench.run_stream(dut, beats, len(beats), drain=300)
    ends = rtl_bench.run_stream.last_cycles[1].reshape(4, -1)[:, -1]
    per = np.diff(ends) / (w * h)
    c = GaussSplit.cycles_per_pixel(cfg=cfg, x_lanes=xl, y_lanes=yl)
    print(f"GaussSplit small {w}x{h}, lanes {xl}/{yl}: schedule {c:.2f}, measured "
          f"{per.round(3).tolist()} cycles/pixel")
    assert (per <= 1.25 * c).all()


def _temporal_beats(cfg, n, h, w, seed):
    """Random channel arrays in the temporal output word (``spatial_mid`` Gauss first)
    and their beats in combined order."""
    rng = np.random.default_rng(seed)
    t = cfg.fx.temporal_word
    F = len(cfg.ft_pos)
    chans = []
    beats = []
    for f in range(n):
        a = {k: rng.integers(t.min, t.max + 1, (2, F) + shp) for k, shp in
             (("v", (h, w // 2)), ("h", (h // 2, w)))}
        for k in a:
            a[k][1, 0] = 0                                  # im at fT = 0
        a["h"][:, :, 0, : w // 2] = t.max                   # saturating block
        chans.append(a)
        for k, (c, y, x) in enumerate(combined_order(cfg, w, h)):
            src = a["v"][:, :, y, x // 2] if c == V else a["h"][:, :, y // 2, x]
            beats.append({"re": [int(v) for v in src[0]], "im": [int(v) for v in src[1]],
                          "full": 1, "sof": int(k == 0), "eol": int(k % w == w - 1)})
    return chans, beats


@pytest.mark.parametrize("w,h,lanes,stall", _cases([(8, 6, 1), (12, 10, 2), (24, 8, 3)]))
def test_grid_gabor(stall, w, h, lanes):
    cfg = grid_config()
    chans, beats = _temporal_beats(cfg, 2, h, w, seed=w * h + lanes)
    dut = GridGabor(cfg=cfg, width=w, height=h, lanes=lanes)
    n_out = 2 * (w // 2) * (h // 2)
    got, _ = rtl_bench.run_stream(dut, beats, n_out, stall_in=stall, stall_out=stall,
                                  seed=6, drain=600)
    rows, cols = np.arange(0, h, 2), np.arange(0, w, 2)
    bad = 0
    for f, a in enumerate(chans):
        ex, ey = fixed.gabor_energy(a["h"][0], a["h"][1][1:], a["v"][0], a["v"][1][1:], cfg,
                                    rows, cols)
        part = got[f * len(rows) * len(cols):(f + 1) * len(rows) * len(cols)]
        for n, g in enumerate(part):
            y, x = divmod(n, len(cols))
            ok = (g["ex"] == ex[:, y, x].tolist() and g["ey"] == ey[:, y, x].tolist()
                  and g["sof"] == int(n == 0) and g["eol"] == int(x == len(cols) - 1))
            bad += not ok
    record_beats(n_out, n_differing=bad)
    assert bad == 0


def _paced(dut, beats, pace: int, max_cycles: int):
    """``beats`` into ``dut``, a new one at most every ``pace`` cycles, the output never
    stalled: ``(cycle, ex)`` of every output beat, until the input is all taken and
    2,000 cycles pass with no output."""
    from amaranth.sim import Simulator
    outs = []
    sim = Simulator(dut)
    sim.add_clock(1e-8)

    async def bench(ctx):
        ctx.set(dut.o.ready, 1)
        k, last, idle = 0, -pace, 0
        for cycle in range(max_cycles):
            feed = k < len(beats) and cycle - last >= pace
            ctx.set(dut.i.valid, int(feed))
            if feed:
                ctx.set(dut.i.payload, beats[k])
            _, _, ready, valid, ex = await ctx.tick().sample(dut.i.ready, dut.o.valid,
                                                             dut.o.payload.ex)
            if feed and ready:
                k, last = k + 1, cycle
            if valid:
                outs.append((cycle, [int(v) for v in ex]))
            idle = 0 if (feed and ready) or valid else idle + 1
            if k == len(beats) and idle > 2000:
                break

    sim.add_testbench(bench)
    sim.run()
    return outs


def test_grid_gabor_slow_input():
    """One temporal beat every 5 cycles (the temporal filter's pace in a pipeline): the
    vertical filter finishes an output before the vertical row that fed it has all
    arrived and holds until the horizontal words after that row come; its queue lets
    them come (without it this stops after the first rows)."""
    cfg = grid_config()
    w, h = 24, 20
    chans, beats = _temporal_beats(cfg, 1, h, w, seed=4)
    got = [ex for _, ex in _paced(GridGabor(cfg=cfg, width=w, height=h, lanes=1), beats,
                                  5, 40_000)]
    rows, cols = np.arange(0, h, 2), np.arange(0, w, 2)
    a = chans[0]
    ex, _ = fixed.gabor_energy(a["h"][0], a["h"][1][1:], a["v"][0], a["v"][1][1:], cfg,
                               rows, cols)
    assert len(got) == rows.size * cols.size
    assert got == ex.reshape(ex.shape[0], -1).T.tolist()


def test_hd_build_schedule():
    """The hd build (1280x720 at 30 fps, 200 MHz): its configuration is the stride-2
    grid in the Gauss-first order, every stage's schedule within the budget, and its
    memories (line windows, forest, buffers) within 80% of the XC7Z045's block RAM
    before packing (``make stages``)."""
    from tauflow.model.config import DEFAULT
    from tauflow.rtl.pipeline import BUILDS
    from tauflow.tools import stages
    b = BUILDS["hd"]
    cfg = b.config(DEFAULT)
    assert cfg.stride == 2 and cfg.fx.gauss_first and DEFAULT.stride == 1
    assert b.config(cfg) == cfg and BUILDS["fast"].config(DEFAULT) is DEFAULT
    rows = stages.table(DEFAULT, 1280, 720, "hd")
    assert max(r["cycles"] for r in rows) <= b.budget < 7.3
    names = [r["stage"] for r in rows]
    assert "Gauss of the DoG (both channels)" in names and "spatial energies" not in names
    bits = sum(r["bits"] or 0 for r in rows)
    assert bits < 0.8 * 545 * 36 * 1024


def test_grid_gabor_filters_work_side_by_side():
    """No output stalls, a temporal beat every 2 cycles (a pipeline's pace): the two
    Gabor passes compute at the same time, so a frame takes one filter's cycles per
    camera pixel (``period / 4`` with one lane), not more (without the horizontal
    words' queue: 3.45 here against 2.75)."""
    cfg = grid_config()
    w, h, n = 48, 24, 3
    chans, beats = _temporal_beats(cfg, n, h, w, seed=8)
    outs = [c for c, _ in _paced(GridGabor(cfg=cfg, width=w, height=h, lanes=1), beats,
                                 2, 200_000)]
    assert len(outs) == n * (w // 2) * (h // 2)
    ends = np.array(outs).reshape(n, -1)[:, -1]
    per = np.diff(ends) / (w * h)
    c = GridGabor.cycles_per_pixel(cfg=cfg, lanes=1)
    print(f"GridGabor small {w}x{h}, a beat every 2 cycles: schedule {c:.2f}, measured "
          f"{per.round(3).tolist()} cycles/pixel")
    assert (per <= 1.1 * c).all()
