"""Soak (``make regress``): 1,000 frames through the Verilator-only testbench.

The small configuration in the fast build's form (folded spatial lanes, forest lanes,
DDR frame store behind the testbench's AXI4 memory model), random stalls on every port
(``s_axis``, ``m_axis`` and the five memory channels, ``random:p=0.25``), on a stream of
scenes that change every 5 to 60 frames without warning (looming, translating, still,
each at a random brightness and some flickering +-5% frame to frame).  Every result beat
is compared with the fixed-point model; a beat lost or invented fails the testbench
(exactly ``n_out`` beats, then 1,000 quiet cycles).  The testbench's longest input
refusal and longest pixel-to-result time are checked against the bounds the data sheet
states (``LATENCY_BOUND``, ``REFUSAL_BOUND``) and printed.
"""

from __future__ import annotations

import numpy as np
import pytest

from tauflow.model import data, sequences
from tauflow.rtl.core import Core
from tauflow.sim import runner

from conftest import record_beats
from helpers import QUICK, expected_results, got_beats, pack, small_forest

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
