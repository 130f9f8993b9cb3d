"""TTC code stage (rtl/ttc_lut.py) against tauflow.model.fixed.ttc_codes, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from tauflow.model import fixed
from tauflow.model.ttc import Calibration
from tauflow.model.config import DEFAULT, small_config
from tauflow.rtl.layouts import div_s_layout, ttc_layout
from tauflow.rtl.ttc_lut import TtcLut
from tauflow.sim import runner

from conftest import record_beats
from rtl_bench import STALL_PARAMS, frame_beats, run_cocotb, run_stream


def ttc_inputs(cfg, n: int, seed: int, cal=None):
    """``div_s`` codes hitting every boundary, its neighbours and random values; random
    validity."""
    rng = np.random.default_rng(seed)
    b = fixed.ttc_boundaries(cfg, cal)
    fmt = cfg.fx.div
    edge = np.concatenate([b - 1, b, b + 1, [fmt.min, fmt.max, 0, -1, 1]])
    rand = rng.integers(fmt.min, fmt.max + 1, size=n)
    near = rng.integers(int(b.min()) - 50, int(b.max()) + 50, size=n)
    d = np.concatenate([edge, rand, near])[:n] if n < len(edge) else \
        np.concatenate([edge, rand[:max(0, (n - len(edge)) // 2)], near])[:n]
    valid = rng.random(n) < 0.8
    valid[:len(edge)] = True
    return np.where(valid, d, 0), valid


CAL = Calibration(a=1.4, c=0.8)


@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("cfg,cal", [(DEFAULT, None), (small_config(), None), (DEFAULT, CAL)],
                         ids=["default", "small", "calibrated"])
def test_ttc_lut(cfg, cal, stall):
    h, w = 8, 40
    d, valid = ttc_inputs(cfg, h * w, seed=5, cal=cal)
    d, valid = d.reshape(1, h, w), valid.reshape(1, h, w)
    beats = frame_beats({"div_s": d, "valid": valid}, (h, w), 1)
    want = frame_beats({"ttc": fixed.ttc_codes(d, valid, cfg, cal)}, (h, w), 1)
    got, _ = run_stream(TtcLut(cfg=cfg, cal=cal), beats, len(beats), stall_in=stall,
                        stall_out=stall, seed=2)
    assert got == want
    record_beats(len(got))


# --- cocotb + Verilator ----------------------------------------------------------------


def real_div_s(h: int, w: int):
    """``(div_s, valid)`` of the model's chain on a looming Middlebury sequence."""
    from helpers import div_set
    div2, ok = div_set(h, w)
    res = [fixed.smooth(div2[f], ok[f], DEFAULT) for f in range(2)]
    return np.stack([r[0] for r in res]), np.stack([r[1] for r in res])


@pytest.mark.parametrize("stall", STALL_PARAMS)
def test_ttc_cocotb(stall):
    h, w = 64, 96
    d, valid = real_div_s(h, w)
    rd, rv = ttc_inputs(DEFAULT, h * w, seed=14)
    d[1], valid[1] = rd.reshape(h, w), rv.reshape(h, w)
    codes = fixed.ttc_codes(d, valid, DEFAULT)
    assert len(np.unique(codes[0])) > 10 and len(np.unique(codes[1])) > 40
    res = run_cocotb(
        TtcLut(cfg=DEFAULT), name="ttc-default",
        layout_in=div_s_layout(DEFAULT), layout_out=ttc_layout(DEFAULT),
        inputs={"div_s": d, "valid": valid}, outputs={"ttc": codes}, stall=stall)
    if stall == "none":
        assert (res.latency == TtcLut.latency(DEFAULT)).all()
        assert np.array_equal(res.cycles_in, np.arange(d.size) + res.cycles_in[0])


def test_ttc_lint():
    runner.lint(TtcLut(cfg=DEFAULT), name="ttc-default")
