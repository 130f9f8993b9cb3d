# amaranth: UnusedElaboratable=no
# (This module builds stages only to read their schedules; they are never elaborated.)
"""Cycles per pixel, latency, multipliers and memory of each RTL stage: ``make stages``.

``python -m tauflow.tools.stages`` prints, for every named build at its target (frame
size, rate and clock: :class:`~tauflow.rtl.pipeline.Build`, whose budget is the cycles per
pixel the target allows), each stage's steady-state cycles per
pixel (per-frame line-window fill and drain excluded; the stage docstrings give them),
its latency in cycles where it is a constant, and its multipliers and memory bits.
The numbers come from the stages' own schedule functions, which the tests check
against simulation.
"""

from __future__ import annotations

import argparse

from tauflow.model.config import DEFAULT, Config

from tauflow.rtl.ddr_history import DdrHistory
from tauflow.rtl.dog import DoG
from tauflow.rtl.frame_history import FrameHistory
from tauflow.rtl.pipeline import BUILDS
from tauflow.rtl.smooth import Smooth
from tauflow.rtl.folded import spatial_stage
from tauflow.rtl.temporal_gabor import TemporalGabor
from tauflow.rtl.ttc_lut import TtcLut

__all__ = ["table", "main"]

def table(cfg: Config, width: int, height: int, build) -> list[dict]:
    """One row per stage of ``build`` (a name of ``BUILDS`` or a ``Build``) at ``width`` x
    ``height``: ``stage``, ``setting``, ``cycles`` (per camera pixel), ``latency``,
    ``mults``, ``bits``."""
    from tauflow.rtl.features import Features
    from tauflow.rtl.forest import Forest, forest_worst_case

    b = BUILDS[build] if isinstance(build, str) else build
    cfg = b.config(cfg)
    fw, fl = b.walkers, b.lanes
    fcyc, flat = forest_worst_case(cfg.max_depth, fw, fl)
    tg = TemporalGabor(cfg=cfg, width=width, height=height, mults=b.temporal_mults)
    ft = Features(cfg=cfg, cycles=b.feature_cycles)
    # Gauss first the stages after the spatial one see a grid point per s^2 pixels: their
    # cycles per camera pixel are their cycles per beat over s^2
    per = cfg.stride ** 2 if cfg.fx.gauss_first else 1

    def px(c):
        c = c / per
        return round(c, 2) if c % 1 else int(c)

    if cfg.fx.gauss_first:
        spatial = _gauss_first_rows(cfg, width, b)
    else:
        sp = spatial_stage(cfg, b.spatial_cycles, b.spatial_form)
        spatial = [
            {"stage": "spatial energies (both channels)", "setting": f"cycles={b.spatial_cycles}",
             "cycles": sp.cycles_per_pixel(cfg=cfg, cycles=b.spatial_cycles),
             "latency": "data-dependent (line windows)",
             "mults": sp.multipliers_of(cfg=cfg, cycles=b.spatial_cycles),
             "bits": sp.memory_bits(cfg=cfg, width=width, cycles=b.spatial_cycles)}]
    gw = -(-width // cfg.stride)
    return [
        {"stage": "DoG", "setting": f"mults={b.dog_mults}",
         "cycles": DoG.cycles_per_pixel(cfg=cfg, mults=b.dog_mults),
         "latency": f"{DoG.min_latency(mults=b.dog_mults)} after pixel (y+r, x+r)",
         "mults": 2 * b.dog_mults, "bits": (cfg.dog_size - 1) * width * cfg.fx.pixel.width},
        {"stage": f"frame history ({b.frame_store}) + temporal Gabor",
         "setting": f"mults={b.temporal_mults}",
         "cycles": tg.cycles, "latency": str(tg.latency), "mults": tg.multipliers,
         "bits": (DdrHistory(cfg=cfg, width=width, height=height,
                             slots=b.ddr_slots).buffer_bits()
                  if b.frame_store == "ddr"
                  else FrameHistory.memory_bits(cfg=cfg, width=width, height=height))},
        *spatial,
        {"stage": "features (log2)", "setting": f"cycles={b.feature_cycles}",
         "cycles": px(ft.cycles), "latency": str(ft.latency), "mults": 0,
         "bits": 5 * (1 << cfg.fx.log_mantissa) * cfg.fx.log_frac},
        {"stage": f"forest ({cfg.n_trees} tree engines)", "setting": f"w={fw} l={fl} b={b.forest_banks}",
         "cycles": px(fcyc), "latency": f"{flat} (worst case)",
         "mults": 0, "bits": Forest.memory_bits(cfg, walkers=fw, lanes=fl, banks=b.forest_banks)},
        {"stage": "divergence", "setting": "", "cycles": px(1), "latency": "4 after pixel (y+1, x+1)",
         "mults": 0, "bits": 2 * gw * (cfg.fx.flow.width + 1)},
        {"stage": "smoothing (NS x NS)", "setting": "", "cycles": px(1),
         "latency": f"{Smooth.min_latency(cfg)} after pixel (y+r, x+r)", "mults": 1,
         "bits": None},
        {"stage": "TTC table", "setting": "", "cycles": px(1), "latency": str(TtcLut.latency(cfg)),
         "mults": 0, "bits": 0},
    ]


def _gauss_first_rows(cfg: Config, width: int, b) -> list[dict]:
    """The Gauss-first grid stage's two parts (:mod:`tauflow.rtl.gauss_first`), with the
    lanes the pipeline gives them."""
    from tauflow.rtl.folded import LanedFilter, combine_plan
    from tauflow.rtl.gauss_first import GaussSplit, GridGabor, stage_lanes
    from tauflow.rtl.spatial_energy import _signals

    s, nsig = cfg.stride, _signals(cfg)[1]
    gl, sl = stage_lanes(cfg, width, b.spatial_cycles)
    period = GridGabor.period_of(cfg=cfg)
    word = cfg.fx.spatial_mid.width * nsig
    # the vertical channel's line memory (ns + s lines of the grid columns), its input
    # queue (a row), the horizontal channel's row windows
    gabor_bits = ((cfg.ns + s) * (width // s) + width // s + 16
                  + sl * LanedFilter.x_depth(cfg, sl, s)) * word
    return [
        {"stage": "Gauss of the DoG (both channels)", "setting": f"lanes={gl}",
         "cycles": round(GaussSplit.cycles_per_pixel(cfg=cfg, x_lanes=gl, y_lanes=gl), 2),
         "latency": "data-dependent (line windows)", "mults": 2 * gl,
         "bits": GaussSplit.memory_bits(cfg=cfg, width=width, x_lanes=gl)
                 + (width // s + width + 16) * cfg.fx.dog.width},
        {"stage": "Gabor energies at the grid points", "setting": f"lanes={sl}",
         "cycles": round(GridGabor.cycles_per_pixel(cfg=cfg, lanes=sl), 2),
         "latency": "data-dependent (line windows)",
         "mults": 2 * sl * (nsig * len(cfg.fs) + combine_plan(cfg, period)[0]),
         "bits": gabor_bits},
    ]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tauflow.tools.stages", description=__doc__)
    p.parse_args(argv)
    for build, b in BUILDS.items():
        width, height, budget = b.target.width, b.target.height, b.budget
        rows = table(DEFAULT, width, height, build)
        grid = f"; probe grid, stride {b.stride}, Gauss first" if b.gauss_first else ""
        worst = max(r["cycles"] for r in rows)
        print(f"{build} build ({width}x{height} at {b.target.fps:g} fps, {b.clock_mhz:g} MHz; "
              f"budget {budget:.2f} cycles/pixel): "
              f"slowest stage {worst} cycles/pixel -> "
              f"{'meets' if worst <= budget else 'MISSES'} the budget{grid}")
        print(f"  {'stage':<34} {'setting':<12} {'cyc/px':>6} {'mults':>6} {'mem bits':>10}  latency")
        for r in rows:
            bits = "" if r["bits"] is None else f"{r['bits']:,}"
            print(f"  {r['stage']:<34} {r['setting']:<12} {r['cycles']:>6} {r['mults']:>6} "
                  f"{bits:>10}  {r['latency']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
