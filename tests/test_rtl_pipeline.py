# amaranth: UnusedElaboratable=no
# (Amaranth reads that option on line 1 only: constructor-error tests leave components unelaborated.)
"""The whole pipeline (rtl/pipeline.py) against the fixed-point model, every result beat.

cocotb + Verilator (the generic ``runner.run_stream`` harness) on looming and
translating crops of a Middlebury validation image (never an evaluation image), small
configuration and frames, under no, periodic and random stalls on input and output;
with the debug results (flow and smoothed divergence compared too) and without; with
2x downsampling in front.  The full configuration runs through the whole core in
``test_rtl_core_long.py`` (320 x 240, ``make regress``).
Each result is compared with ``FixedModel.run`` on the same frames: frames before the
first whole window must be INVALID, and every later beat equal.
"""

from __future__ import annotations

import numpy as np
import pytest

from tauflow.model import fixed
from tauflow.model.fixed import FixedModel
from tauflow.model.nodemem import QuantForest
from tauflow.rtl.layouts import pixel_layout, result_layout
from tauflow.rtl.pipeline import BUILDS, Pipeline
from tauflow.sim import runner

from conftest import record_beats
from rtl_bench import STALL_PARAMS
from helpers import QUICK, expected_results, frames_of, pixel_columns, small_forest


def run_pipeline(cfg, forest, frames, build, *, stall="none", seed=1, name=None):
    n, H, W = frames.shape
    f = build.downsample
    h, w = H // f, W // f
    model = FixedModel(cfg, forest)
    dut = Pipeline(cfg=cfg, qforest=model.qforest, cal=model.cal, width=w, height=h,
                   build=build)
    gw, gh = dut.grid_size
    core_frames = fixed.downsample(frames, f)
    want, _ = expected_results(cfg, forest, core_frames, build.debug)
    s = f"-s{cfg.stride}" if cfg.stride > 1 else ""
    res = runner.run_stream(
        dut, name=name or f"pipeline-{cfg.name}-{build.name}-{w}x{h}-d{int(build.debug)}-f{f}{s}",
        layout_in=pixel_layout(cfg), layout_out=result_layout(cfg, build.debug),
        inputs=pixel_columns(frames), n_out=n * gh * gw, stall_in=stall, stall_out=stall,
        seed=seed, scale=4, const={"threshold": fixed.energy_threshold_code(cfg)})
    return res, want, (gh, gw)


def check(res, want, shape):
    h, w = shape
    n = len(want["ttc"])
    k = np.arange(n)
    assert np.array_equal(res.out["sof"], (k % (h * w) == 0).astype(np.int64))
    assert np.array_equal(res.out["eol"], (k % w == w - 1).astype(np.int64))
    for f in ("ttc", "valid", "vx", "vy", "div_s"):
        if f not in want:
            continue
        got, exp = res.out[f], want[f]
        if f in ("vx", "vy", "div_s"):
            got, exp = got[want["known"]], exp[want["known"]]
        bad = np.flatnonzero(got != exp)
        if bad.size:
            record_beats(n, n_differing=bad.size)
        assert bad.size == 0, (f"{f}: {bad.size} of {got.size} beats differ; first at "
                               f"beat {bad[0]}: {got[bad[0]]} != {exp[bad[0]]}")
    record_beats(n)


@pytest.mark.slow
@pytest.mark.parametrize("stall", STALL_PARAMS)
def test_pipeline_looming_debug(stall):
    cfg, forest = small_forest()
    frames = frames_of("looming", cfg, cfg.nt + 2, 32, 40)
    res, want, shape = run_pipeline(cfg, forest, frames, QUICK.replace(debug=True),
                                    stall=stall)
    check(res, want, shape)
    # The test means something: some results are valid TTC, some beats not.
    valid = want["valid"].astype(bool)
    assert valid.any() and (~valid[want["known"]]).any()


# Both in make regress: the core tests (test_rtl_core.py) stream the same results-only
# pipeline in make test.
@pytest.mark.slow
@pytest.mark.parametrize("kind", ["looming", "translation"])
def test_pipeline_results_only(kind):
    cfg, forest = small_forest()
    frames = frames_of(kind, cfg, cfg.nt + 2, 32, 40)
    res, want, shape = run_pipeline(cfg, forest, frames, QUICK, stall="random", seed=4)
    check(res, want, shape)


@pytest.mark.slow
@pytest.mark.parametrize("stall", ["none", "random"])
def test_pipeline_parallel_spatial(stall):
    """The parallel spatial stage (register windows, rtl/spatial_energy.py: the fast
    build's) in the whole pipeline: ``spatial_cycles < ns``."""
    cfg, forest = small_forest()
    build = QUICK.replace(name="quick-parallel", spatial_cycles=4, spatial_form="parallel",
                          debug=True)
    frames = frames_of("looming", cfg, cfg.nt + 2, 32, 40)
    res, want, shape = run_pipeline(cfg, forest, frames, build, stall=stall, seed=5)
    check(res, want, shape)
    assert want["valid"].astype(bool).any()
    if stall == "none":
        h, w = shape
        per_frame = np.diff(res.cycles_out[::h * w]) / (h * w)
        print(f"parallel spatial pipeline: {per_frame.round(2).tolist()} cycles/pixel per frame")


def test_pipeline_downsample():
    """2x downsampling in front: 80x64 camera frames through a 40x32 core."""
    cfg, forest = small_forest()
    frames = frames_of("looming", cfg, cfg.nt + 1, 32, 40, factor=2)
    res, want, shape = run_pipeline(cfg, forest, frames,
                                    QUICK.replace(name="quick-ds2", downsample=2, debug=True),
                                    stall="random", seed=2)
    check(res, want, shape)


@pytest.mark.slow    # the core's probe-grid tests run in make test (on an even frame)
def test_pipeline_probe_grid():
    """Stride 2 (``Config.stride``) on a 57x45 frame: the results are the probe grid's,
    29x23 a frame (the last grid column is 56), divergence, smoothing and table on the
    grid, bit for bit the fixed-point model's, under random stalls."""
    cfg, forest = small_forest()
    cfg = cfg.replace(stride=2)
    frames = frames_of("looming", cfg, cfg.nt + 2, 45, 57)
    res, want, shape = run_pipeline(cfg, forest, frames, QUICK.replace(debug=True),
                                    stall="random", seed=6)
    assert shape == (23, 29)
    check(res, want, shape)
    valid = want["valid"].astype(bool)
    assert valid.any() and (~valid[want["known"]]).any()


@pytest.mark.slow
def test_pipeline_gauss_first_grid():
    """The Gauss-first grid stage (``Build.gauss_first``, stride 2) in the pipeline on a
    56x44 frame: each channel's Gauss before the frame history, the Gabor passes at the
    grid points, the features and the forest on the 28x22 grid only; flow, smoothed
    divergence and TTC bit for bit the Gauss-first fixed-point model's, under random
    stalls.  (``make regress``; in ``make test`` the core's
    ``test_core_probe_grid_verilator_testbench[gauss-first]`` runs the same pipeline.)"""
    cfg, forest = small_forest()
    build = QUICK.replace(name="quick-gf", stride=2, gauss_first=True, debug=True)
    cfg = build.config(cfg)
    frames = frames_of("looming", cfg, cfg.nt + 2, 44, 56)
    res, want, shape = run_pipeline(cfg, forest, frames, build, stall="random", seed=6)
    assert shape == (22, 28)
    check(res, want, shape)
    known = want["known"]
    assert (want["vx"][known] != 0).mean() > 0.3 and want["valid"].any()


@pytest.mark.slow    # (make report and make bench measure the cores' throughput)
def test_pipeline_throughput():
    """Steady-state cycles per pixel equal the slowest stage's, and the first result's
    latency, measured without stalls (printed for the record)."""
    cfg, forest = small_forest()
    frames = frames_of("translation", cfg, 3, 32, 40)
    res, want, shape = run_pipeline(cfg, forest, frames, QUICK)
    check(res, want, shape)
    h, w = shape
    per_frame = np.diff(res.cycles_out[::h * w])
    assert per_frame.size == 2 and abs(per_frame[1] - per_frame[0]) <= 2
    print(f"cycles/pixel {per_frame[-1] / (h * w):.2f}, latency "
          f"{res.cycles_out[0] - res.cycles_in[0]} cycles")


@pytest.mark.parametrize("build,stride", [("default", 1), ("quick", 1), ("quick", 2)])
def test_pipeline_lint(build, stride):
    cfg, forest = small_forest()
    cfg = cfg.replace(stride=stride)
    model = FixedModel(cfg, forest)
    b = BUILDS.get(build, QUICK).replace(debug=True)
    w, h = (41, 31) if stride > 1 else (40, 32)     # odd: a grid line ends before the frame's
    runner.lint(Pipeline(cfg=cfg, qforest=model.qforest, cal=model.cal, width=w, height=h,
                         build=b), name=f"pipeline-{build}-s{stride}")


def test_pipeline_bad_sizes():
    cfg, forest = small_forest()
    q = QuantForest.from_forest(forest, cfg)
    with pytest.raises(ValueError, match="factor must be 1, 2 or 4"):
        Pipeline(cfg=cfg, qforest=q, width=40, height=32, build=QUICK.replace(downsample=3))
    with pytest.raises(ValueError, match="frame_store"):
        Pipeline(cfg=cfg, qforest=q, width=40, height=32, build=QUICK.replace(frame_store="x"))
