"""Long regression (``make regress``): the named builds at their target frame sizes (the
default core at 320 x 240, the fast one at 640 x 480, the hd one at 1280 x 720 on its
stride-2 grid; the fast and hd builds on small frames too) on the Army
looming sequence of the paper's Figure 4, through the Verilator-only testbench.

The core of each build with debug results (flow and smoothed divergence on the
stream too), the default configuration and the shipped forest, streams ``nt + 2``
frames of the Section 3.2 Army sequence (camera approaching from 4.5 s at 30 fps)
starting where the TTC is about 2.5 s.  Every result beat must equal the fixed model's;
the global-average TTC per frame (``tauflow.model.ttc.global_ttc``) of the RTL's codes
must equal the model's, and lie near the ground truth.  Prints the measured cycles per
pixel and latency, and keeps the result beats in ``build/regress/army_<size>.npz``
(``army_320x240.npz``: the notebook's full-configuration panel).
"""

from __future__ import annotations

import numpy as np
import pytest

from tauflow.model import data, fixed
from tauflow.model import ttc as ttc_mod
from tauflow.model.config import DEFAULT
from tauflow.model.evaluate import TTC0
from tauflow.model.forest import load_default
from tauflow.model.sequences import ttc_looming
from tauflow.rtl.core import Core, out_layout
from tauflow.rtl.pipeline import BUILDS
from tauflow.sim import runner

from conftest import record_beats

pytestmark = pytest.mark.slow


ARMY = [  # (build, width, height): each build at its target's frame size, and the fast
    # build on a small frame too (a tenth of the simulation)
    pytest.param("default", 320, 240, id="default-320x240"),
    pytest.param("fast", 640, 480, id="fast-640x480"),
    pytest.param("fast", 128, 96, id="fast-128x96"),
    pytest.param("hd", 1280, 720, id="hd-1280x720"),
    pytest.param("hd", 160, 96, id="hd-160x96"),
]


@pytest.mark.parametrize("build_name,w,h", ARMY)
def test_army(build_name, w, h):
    cfg = DEFAULT
    forest = load_default(cfg)
    # The build (frame store in DDR: the testbench's AXI4 memory model) with debug results.
    build = BUILDS[build_name].replace(name=f"{build_name}-debug", debug=True)
    seq = ttc_looming(data.eval_source("Army"), shape=(h, w), ttc0=TTC0, fps=cfg.fps)
    k0 = int(round((TTC0 - 2.5) * cfg.fps)) - cfg.nt + 1
    frames = seq.frames[k0:k0 + cfg.nt + 2]
    n, h, w = frames.shape
    dut = Core.from_forest(forest, cfg=cfg, width=w, height=h, build=build)
    model = dut.model
    cfg = model.cfg                      # the build's probe grid and order applied
    gh, gw = cfg.grid_shape(h, w)        # one result a grid point
    exe = runner.build_core_exe(dut, name=f"core-exe-{build_name}-{w}x{h}")
    res = runner.run_core_exe(exe, frames, n * gh * gw, run_name="army")

    lay = out_layout(cfg, True)
    codes = (res.tdata >> np.uint64(lay["ttc"].offset)) & np.uint64((1 << lay["ttc"].width) - 1)
    codes = codes.astype(np.int64).reshape(n, gh, gw)

    def field(name):
        f = lay[name]
        v = ((res.tdata >> np.uint64(f.offset)) & np.uint64((1 << f.width) - 1)).astype(np.int64)
        return np.where(v >= 1 << (f.width - 1), v - (1 << f.width), v).reshape(n, gh, gw)

    vx, vy, ds = field("vx"), field("vy"), field("div_s")
    assert (codes[:cfg.nt - 1] == fixed.INVALID(cfg)).all()
    got_ttc, want_ttc, gt = [], [], []
    compared = 0
    for r in model.run(frames):
        k = r.frame
        compared += codes[k].size
        for name, got in (("ttc", codes[k]), ("vx", vx[k]), ("vy", vy[k]), ("div_s", ds[k])):
            bad = np.argwhere(got != r.codes[name])
            assert bad.size == 0, (f"frame {k} {name}: {len(bad)} pixels differ, first "
                                   f"{tuple(bad[0])}: {got[tuple(bad[0])]} != "
                                   f"{r.codes[name][tuple(bad[0])]}")
        got_ttc.append(ttc_mod.global_ttc(fixed.ttc_from_code(codes[k], cfg), cfg))
        want_ttc.append(ttc_mod.global_ttc(r.ttc, cfg))
        gt.append(float(seq.ttc[k0 + k]))
    record_beats(compared)
    # (NaN where no pixel of the frame is valid: a frame barely larger than the margins)
    assert np.array_equal(got_ttc, want_ttc, equal_nan=True), (got_ttc, want_ttc)
    if (w, h) == (build.target.width, build.target.height):     # a whole camera frame
        assert np.all(np.abs(np.array(got_ttc) - np.array(gt)) < 0.5), (got_ttc, gt)
    assert np.array_equal(res.tuser.reshape(n, -1)[:, 0], np.ones(n))
    per_px = res.cycles_per_frame() / (h * w)
    # For the notebook's full-configuration panel (notebooks/compare.ipynb).
    out = runner.ROOT / "build" / "regress"
    out.mkdir(parents=True, exist_ok=True)
    tag = f"{w}x{h}" if build_name == "default" else f"{build_name}_{w}x{h}"
    np.savez_compressed(out / f"army_{tag}.npz", tdata=res.tdata, k0=k0, n=n,
                        rtl_ttc=np.array(got_ttc), model_ttc=np.array(want_ttc),
                        gt=np.array(gt), cycles_per_pixel=per_px, latency=res.latency)
    print(f"\nArmy {build_name} {w}x{h}: global TTC RTL {np.round(got_ttc, 3).tolist()} s, ground truth "
          f"{np.round(gt, 3).tolist()} s; {per_px.mean():.2f} cycles/pixel, latency "
          f"{res.latency} cycles")
