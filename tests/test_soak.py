"""Soak (``make regress``): 1,000 frames through the Verilator-only testbench, clean and
with malformed frames and memory errors mixed in; and 100 frames of 320 x 240 through
the default build, malformed frames and memory errors mixed in.

The small configuration in the fast build's form (folded spatial lanes, forest lanes,
DDR frame store behind the testbench's AXI4 memory model), random stalls on every port
(``s_axis``, ``m_axis`` and the five memory channels, ``random:p=0.25``), on a stream of
scenes that change every 5 to 60 frames without warning (looming, translating, still,
each at a random brightness and some flickering +-5% frame to frame).  Every result beat
is compared with the fixed-point model; a beat lost or invented fails the testbench
(exactly ``n_out`` beats, then 1,000 quiet cycles).  The testbench's longest input
refusal and longest pixel-to-result time are checked against the bounds the data sheet
states (``LATENCY_BOUND``, ``REFUSAL_BOUND``) and printed.

The second soak mixes into the same kind of stream, at seeded random places, malformed
frames (a short line, stray pixels, a frame cut short by an early ``sof``, a missing
``tlast``: the framer's mending rule, ``helpers.mend``) and memory errors (SLVERR on read
beats, DECERR on write beats, drawn per beat: ``tauflow.sim.faults`` rules in the
testbench's memory model).  Every result beat is the model's on the mended frames or
INVALID; every frame whose window holds no malformed frame and no faulty word is the
model's exactly; one result frame leaves per frame begun.  The 320 x 240 soak does the
same with the default configuration, the shipped forest and the default build (debug
results), its events placed so that the stream is clean again for the last third (the
window is ``nt`` = 15 frames: an event taints about 16).
"""

from __future__ import annotations

import numpy as np
import pytest

from tauflow.model import data, sequences
from tauflow.model.config import DEFAULT
from tauflow.model.forest import load_default
from tauflow.rtl.core import Core
from tauflow.rtl.ddr_history import DdrHistory
from tauflow.rtl.pipeline import BUILDS
from tauflow.sim import runner
from tauflow.sim.faults import Fault

from conftest import record_beats
from helpers import (QUICK, check_tainted, expected_results, got_beats, mend, pack,
                     small_forest)

pytestmark = pytest.mark.slow

#: The build under soak: the fast build's form on the small configuration.
SOAK_BUILD = QUICK.replace(name="quick-fast", spatial_cycles=3, walkers=2, lanes=3,
                           forest_banks=1, frame_store="ddr", debug=True)


def scene_stream(cfg, n: int, h: int, w: int, seed: int) -> np.ndarray:
    """``n`` uint8 frames of ``h x w``: scenes of 5-60 frames, each a random validation
    view looming, translating or still, scaled in brightness, a third of them
    flickering."""
    rng = np.random.default_rng(seed)
    views = [im for _, im in data.validation_images(6, size=(h + 16, w + 16))]
    out: list[np.ndarray] = []
    while len(out) < n:
        img = views[rng.integers(len(views))]
        k = int(rng.integers(5, 61))
        kind = rng.integers(3)
        if kind == 0:
            seq = sequences.looming(img, float(rng.uniform(0.01, 0.06)), k).frames
        elif kind == 1:
            seq = sequences.translation(img, *rng.uniform(-3, 3, 2), k).frames
        else:
            seq = np.repeat(img[None], k, axis=0)
        gain = rng.uniform(0.5, 1.3)
        if rng.random() < 1 / 3:
            gain = gain * (1 + rng.uniform(-0.05, 0.05, k))[:, None, None]
        f = np.clip(np.asarray(seq, np.float64) * gain, 0, 255).round().astype(np.uint8)
        out.extend(f[:, 8:8 + h, 8:8 + w])
    return np.stack(out[:n])


def test_soak_1000_frames():
    cfg, forest = small_forest()
    h, w, n = 32, 40, 1000
    frames = scene_stream(cfg, n, h, w, seed=2026)
    dut = Core.from_forest(forest, cfg=cfg, width=w, height=h, build=SOAK_BUILD)
    exe = runner.build_core_exe(dut, name="core-exe-small-quick-fast")
    calm = runner.run_core_exe(exe, frames[:cfg.nt + 2], (cfg.nt + 2) * h * w,
                               run_name="soak-calm")
    res = runner.run_core_exe(exe, frames, n * h * w, seed=11, run_name="soak")
    want, _ = expected_results(cfg, forest, frames, True)
    exp = pack(cfg, True, want)
    assert len(res.tdata) == n * h * w
    # (flow and divergence before the first whole window are don't-care, as in every
    # core test: got_beats masks them)
    got = got_beats(cfg, SOAK_BUILD, {"beats": [f"{int(v):x}" for v in res.tdata]}, want)
    bad = np.flatnonzero(got != exp)
    assert bad.size == 0, f"{bad.size} of {got.size} beats differ, first at {bad[0]}"
    assert (res.tuser.reshape(n, h * w)[:, 0] == 1).all() and res.tuser.sum() == n
    assert (res.tlast.reshape(n * h, w)[:, -1] == 1).all() and res.tlast.sum() == n * h
    record_beats(got.size)
    fig = res.figures
    lat0 = calm.figures["lat_max"]
    print(f"\nsoak: {n} frames of {w}x{h}, {fig['cycles']} cycles "
          f"({fig['cycles'] / (n * h * w):.2f} cycles/pixel) under random:p=0.25 on every "
          f"port; longest input refusal {fig['in_wait_max']} cycles, longest pixel-to-result "
          f"{fig['lat_max']} cycles (unstalled {lat0}); {fig['mem_rd']} read and "
          f"{fig['mem_wr']} write bursts")
    assert 0 < lat0 <= fig["lat_max"] <= LATENCY_BOUND * lat0
    assert fig["in_wait_max"] <= REFUSAL_BOUND


#: Stated bounds for this build under ``random:p=0.25`` on every port (README,
#: robustness; checked by this simulation, not proven): a pixel's result leaves within
#: 1.25 times the unstalled pixel-to-result time, and the input is never refused for
#: more than 2,000 cycles (measured 2026-12-18: 1.021 times, and 1,303 cycles).
LATENCY_BOUND = 1.25
REFUSAL_BOUND = 2000


#: The malformations mixed in (``test_core_malformed_frames`` has one of each).
MALFORMED = ("short", "stray", "early", "tlast")


def malform(frames: np.ndarray, k: int, rng, span=(20, None)) -> tuple[list, dict[int, str]]:
    """Line packets (``(pixels, sof)``) of ``frames`` with ``k`` frames, at seeded random
    places in frames ``span`` (default past the first window, up to the last but one),
    malformed one way each; ``{frame: kind}``."""
    n, h, w = frames.shape
    packets = [(f[y], y == 0) for f in frames for y in range(h)]
    picks = rng.choice(np.arange(span[0], span[1] or n - 1), k, replace=False)
    bad = {int(f): MALFORMED[int(rng.integers(len(MALFORMED)))] for f in picks}
    for fi in sorted(bad, reverse=True):
        j = fi * h + int(rng.integers(1, h - 2))           # a line inside the frame
        kind = bad[fi]
        if kind == "short":
            packets[j] = (packets[j][0][:int(rng.integers(1, w))], False)
        elif kind == "stray":                              # after the frame's last line
            packets.insert(fi * h + h, (np.full(int(rng.integers(1, 2 * w)), 17, np.uint8),
                                        False))
        elif kind == "early":                              # the rest of the frame lost
            del packets[j:fi * h + h]
        else:                                              # two lines joined
            packets[j] = (np.concatenate([packets[j][0], packets[j + 1][0]]), False)
            del packets[j + 1]
    return packets, bad


def soak_with_faults(cfg, forest, build, h: int, w: int, n: int, *, seed: int,
                     malformed: int, faults, stall_seed: int, span=(20, None),
                     exe_name: str):
    """``n`` frames of :func:`scene_stream` with ``malformed`` frames (in frames ``span``)
    and the memory ``faults`` (a function of the read and write beats per frame, and the
    rng) through ``build``'s core, random stalls (seed ``stall_seed``) on every port;
    every result checked (:func:`~helpers.check_tainted`).  Prints the figures; returns
    ``(figures, cycles per pixel, the frames exact)``."""
    src = scene_stream(cfg, n, h, w, seed=seed)
    rng = np.random.default_rng(seed)
    packets, bad = malform(src, malformed, rng, span)
    frames, errors = mend(packets, w, h)
    frames = np.array(frames)
    assert len(frames) == n and len(errors) >= len(bad)
    dut = Core.from_forest(forest, cfg=cfg, width=w, height=h, build=build)
    exe = runner.build_core_exe(dut, name=exe_name)
    bus = dut.signature.members["m_axi"].signature.data_width // 8
    rd, wr = (b * h * w // bus for b in DdrHistory.bytes_per_pixel(cfg))
    faults = faults(rd, wr, rng)
    res = runner.run_core_exe(exe, None, n * h * w, seed=stall_seed, run_name=f"soak-{w}x{h}",
                              packets=packets, size=(w, h), faults=faults)
    fig = res.figures
    hits = fig["fault_hits"]
    assert {x["op"] for x in hits} == {"read", "write"}, hits
    assert {x["resp"] for x in hits} == {f.code for f in faults}
    want, _ = expected_results(cfg, forest, frames, True)
    clean, lost = check_tainted(cfg, build, res, want, (h, w), bad, hits)
    per_px = fig["cycles"] / (n * h * w)
    print(f"\nsoak with faults: {n} frames of {w}x{h}, build {build.name} ({len(bad)} malformed: "
          f"{sorted(bad.items())}; {len(errors)} framer errors), {len(hits)} memory errors "
          f"({sum(x['op'] == 'read' for x in hits)} read, "
          f"{sum(x['op'] == 'write' for x in hits)} write); {len(clean)} frames exact "
          f"({len(clean) * h * w:,} beats), {n - len(clean)} with a malformed frame or "
          f"faulty word in the window (compared: model or INVALID; {lost} results INVALID "
          f"where the model's are valid); {fig['cycles']:,} cycles ({per_px:.2f} "
          f"cycles/pixel); longest input refusal {fig['in_wait_max']:,} cycles")
    return fig, per_px, clean


def test_soak_malformed_frames_and_memory_errors():
    cfg, forest = small_forest()
    h, w, n = 32, 40, 1000

    def faults(rd, wr, rng):      # about 8 error responses each way, drawn per beat
        return [Fault("read", resp="slverr", p=8 / (rd * n), seed=5),
                Fault("write", resp="decerr", p=8 / (wr * n), seed=6)]

    fig, per_px, clean = soak_with_faults(cfg, forest, SOAK_BUILD, h, w, n, seed=2027,
                                          malformed=12, faults=faults, stall_seed=13,
                                          exe_name="core-exe-small-quick-fast")
    assert len(clean) > n // 2
    # An early sof makes the framer pad the rest of that frame while the next waits: the
    # refusal bound grows by a frame's time (at the stream's measured cycles per pixel).
    assert fig["in_wait_max"] <= REFUSAL_BOUND + 1.25 * per_px * h * w


def test_soak_320x240():
    """100 frames of 320 x 240, default build: 2 malformed frames in frames 20-39, one
    SLVERR read beat and one DECERR write beat at seeded random beats of frames 20-44."""
    cfg, forest = DEFAULT, load_default(DEFAULT)
    h, w, n = 240, 320, 100
    build = BUILDS["default"].replace(name="default-debug", debug=True)

    def faults(rd, wr, rng):
        return [Fault("read", resp="slverr", first=int(rng.integers(20 * rd, 45 * rd)),
                      count=1),
                Fault("write", resp="decerr", first=int(rng.integers(20 * wr, 45 * wr)),
                      count=1)]

    # (the Army test's executable: same core, same name)
    _, _, clean = soak_with_faults(cfg, forest, build, h, w, n, seed=2028, malformed=2,
                                   faults=faults, stall_seed=11, span=(20, 40),
                                   exe_name="core-exe-default-320x240")
    # (frames 14-19 before the first event, and from about 62 on after the last)
    assert len(clean) > n // 4
