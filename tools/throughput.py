"""Throughput of the core: simulated cycles per frame, the stages' schedule, frame rates.

:func:`simulate` streams frames of the Army looming sequence through the whole core in
the Verilator-only testbench (``sim/tb_core.cpp``, :mod:`tauflow.sim.runner`) and
measures cycles per frame (between result start-of-frames) and latency (first pixel in
to first result out).  :func:`stage_cycles` is the schedule (``make stages``); the
frame rates of other frame sizes come from it with the measured per-frame excess
(:func:`frame_rates`).
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ['sim_frames', 'simulate', 'stage_cycles', 'frame_cycles', 'frame_rates']


def sim_frames(cfg, width: int, height: int, n: int) -> np.ndarray:
    """``n`` frames of the Army looming sequence (Section 3.2) at ``width`` x ``height``."""
    from tauflow.model import data
    from tauflow.model.evaluate import TTC0
    from tauflow.model.sequences import ttc_looming
    seq = ttc_looming(data.eval_source("Army"), shape=(height, width), ttc0=TTC0,
                      fps=cfg.fps, n=n)
    return seq.frames


def simulate(cfg, forest, build, width: int, height: int, frames: int = 3,
             log=print, mem_latency: int = 0, exe=None) -> dict:
    """Stream ``frames`` frames through the core under the Verilator-only testbench
    (:func:`tauflow.sim.runner.build_core_exe`); returns the cycles per frame (between
    result start-of-frames), per pixel, the latency, and the build and run times.
    ``mem_latency``: cycles the testbench's memory adds to every read burst and write
    response (a DDR build's controller latency; :func:`~tauflow.sim.runner.run_core_exe`).
    ``exe``: the testbench a previous call returned (``"exe"``) for the same build and
    size, run again without elaborating the core."""
    from pathlib import Path

    from tauflow.rtl.core import Core
    from tauflow.sim import runner
    t0 = time.monotonic()
    if exe is None:
        core = Core.from_forest(forest, cfg=cfg, width=width, height=height, build=build)
        exe = runner.build_core_exe(core, name=f"core-exe-report-{build.name}-"
                                    f"{build.frame_store}-{cfg.n_trees}t-{width}x{height}")
        log(f"  Verilator testbench {exe.parent.parent.name}: "
            f"{time.monotonic() - t0:.0f} s to build")
    exe = Path(exe)
    t1 = time.monotonic()
    px = sim_frames(cfg, width, height, frames)
    gh, gw = build.config(cfg).grid_shape(height, width)     # one result a grid point
    run = runner.run_core_exe(exe, px, frames * gw * gh, mem_latency=mem_latency,
                              run_name=f"report-{frames}-lat{mem_latency}")
    t2 = time.monotonic()
    per_frame = run.cycles_per_frame().astype(int).tolist()
    cycles = int(run.figures["cycles"])
    log(f"  simulated {frames} frames of {width}x{height}: {cycles:,} cycles in "
        f"{t2 - t1:.0f} s ({cycles / max(t2 - t1, 1e-9) / 1e3:.0f} kHz)")
    return {"width": width, "height": height, "frames": frames,
            "cycles_per_frame": per_frame,
            "cycles_per_pixel": float(np.mean(per_frame)) / (width * height),
            "latency_cycles": run.latency, "cycles": cycles, "mem_latency": mem_latency,
            "exe": str(exe),
            "build_seconds": round(t1 - t0, 1), "run_seconds": round(t2 - t1, 1),
            "sim_khz": round(cycles / max(t2 - t1, 1e-9) / 1e3, 1)}


def stage_cycles(cfg, build, width: int, height: int) -> dict[str, float]:
    """Steady-state cycles per pixel of each compute stage of ``build`` (the stages'
    schedule functions, as ``make stages``), without per-frame fill and drain."""
    from tauflow.rtl.dog import DoG
    from tauflow.rtl.features import features_plan
    from tauflow.rtl.folded import spatial_stage
    from tauflow.rtl.forest import forest_worst_case
    from tauflow.rtl.temporal_gabor import TemporalGabor
    if build.config(cfg).fx.gauss_first:    # the grid stage's rows, per camera pixel
        from .stages import table
        return {r["stage"]: r["cycles"] for r in table(cfg, width, height, build)
                if r["mults"] or "features" in r["stage"] or "forest" in r["stage"]
                if "smoothing" not in r["stage"]}
    fc, _ = forest_worst_case(cfg.max_depth, build.walkers, getattr(build, "lanes", 1))
    return {"dog": DoG.cycles_per_pixel(cfg=cfg, mults=build.dog_mults),
            "temporal": TemporalGabor.cycles_per_pixel(cfg=cfg, mults=build.temporal_mults),
            "spatial": spatial_stage(cfg, build.spatial_cycles).cycles_per_pixel(
                cfg=cfg, cycles=build.spatial_cycles),
            "features": features_plan(cfg, build.feature_cycles)[0],
            "forest (worst case)": fc}


def frame_cycles(cfg, build, width: int, height: int, fill_rows: float) -> float:
    """Cycles per frame estimated from the schedule: the slowest stage's cycles per
    pixel times ``width * height``, plus ``fill_rows`` rows of ``width`` pixels at that
    rate once per frame (the measured excess: fill and drain, stalls between stages)."""
    c = stage_cycles(cfg, build, width, height)
    return max(c.values()) * width * (height + fill_rows)


def frame_rates(cfg, build, sim: dict, fast=None) -> dict:
    """Frame rates at 320 x 240, 640 x 480, 1280 x 720.

    ``fill_rows`` (the per-frame excess over the slowest stage) is taken from the
    simulation: ``cycles_per_frame / (c_spatial * W) - H``.  The core frame of a camera
    frame ``W x H`` downsampled by ``f`` is ``W/f x H/f``; its input is ``W * H`` camera
    pixels at one per cycle at most (8-bit AXI4-Stream), so the frame takes
    ``max(core cycles of W/f x H/f, W * H)`` cycles (frames from memory, e.g. a VDMA,
    that may be paused).  The core's cycles at a frame size other than the simulated one
    are :func:`frame_cycles` with the measured ``fill_rows``.  The fast build
    (``BUILDS["fast"]``, its own clock) at native size is :func:`frame_cycles` too: a
    schedule estimate, not simulated.
    """
    w0, h0 = sim["width"], sim["height"]
    cpf = float(np.mean(sim["cycles_per_frame"]))
    c = stage_cycles(cfg, build, w0, h0)
    fill = cpf / (max(c.values()) * w0) - h0
    hz = build.clock_mhz * 1e6
    rows = []
    for (W, H), f in (((320, 240), 1), ((640, 480), 2), ((1280, 720), 4)):
        w, h = W // f, H // f
        core = cpf if (w, h) == (w0, h0) else frame_cycles(cfg, build, w, h, fill)
        cyc = max(core, W * H)
        row = {"camera": f"{W}x{H}", "downsample": f, "core_frame": f"{w}x{h}",
               "cycles_per_frame": round(cyc), "fps": hz / cyc,
               "limit": "core" if core >= W * H else "input pixel rate",
               "how": "measured" if (w, h) == (w0, h0) and f == 1 else
                      ("measured cycles/frame of the 320x240 core; input 1 px/cycle"
                       if (w, h) == (w0, h0) else
                       f"schedule at {w}x{h} with the measured fill ({fill:.1f} rows)")}
        if fast is not None:
            fc = frame_cycles(cfg, fast, W, H, fill)
            row["fast"] = {"cycles_per_frame": round(fc), "clock_mhz": fast.clock_mhz,
                           "fps": fast.clock_mhz * 1e6 / fc,
                           "cycles_per_pixel": fc / (W * H),
                           "slowest": max(stage_cycles(cfg, fast, W, H).items(),
                                          key=lambda kv: kv[1])[0]}
        rows.append(row)
    return {"fill_rows": fill, "clock_mhz": build.clock_mhz, "rows": rows}
