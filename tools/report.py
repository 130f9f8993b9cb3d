"""``make report``: resources, throughput, logic depth and memory of the core; the sweep.

``python -m tauflow.tools.report`` builds the core of the default configuration at
320 x 240 (``BUILDS["default"]``, the shipped forest and its TTC calibration, as
``make verilog`` does) with the frame store on chip and in DDR, and writes
``build/report/report.md`` and ``report.json``:

1. **Resources**: Yosys ``synth_xilinx -family xc7 -flatten -noiopad`` (the core is
   not a top level with pins), cell counts as LUT (logic, and LUTs used as memory:
   LUTRAM ``RAM32M`` / ``RAM64M`` / ``RAM64X1D`` / ... and shift registers ``SRL16E`` /
   ``SRLC32E``, counted in the LUTs they occupy), FF, DSP48E1, RAMB36E1 / RAMB18E1
   (RAMB36 equivalents = RAMB36 + RAMB18 / 2), each as a percentage of the XC7Z045
   (ZC706) and the XC7K325T (KC705): one synthesis, two device columns.  Yosys reads
   the core's RTLIL (:func:`core_netlist`: the netlist the Verilog is written from)
   rather than the Verilog, whose per-word memory initialisers exhaust the WebAssembly
   Yosys.  Route ``--synth stages`` (the default, :data:`DEFAULT_ROUTE`) synthesises
   every stage of the pipeline on its own (each direct submodule of
   ``tauflow_core.pipeline``, the register block; a stage larger than
   :data:`MAX_PART` is cut into its submodules in turn), plus the glue (the top and
   pipeline modules with the stages as black boxes), and sums them: no optimisation
   across part boundaries.  ``--synth full`` synthesises the whole flattened core in
   one run (``full.json`` records what each attempt measured).  Results are cached by
   a hash of each part's netlist and the script (``<out>/synth/``), so a re-run only
   synthesises what changed.
2. **Throughput** from simulation of the whole core (the Verilator-only testbench
   ``sim/tb_core.cpp``): cycles per frame (between result start-of-frames), cycles per
   pixel and latency (first pixel in to first result out) on the Army looming
   sequence, then frame rates at 320 x 240, 640 x 480 and 1280 x 720 at the build's
   clock (see :func:`frame_rates` for how each is computed).
3. **Logic depth**: the longest chain of LUTs between registers (Yosys ``ltp`` over
   the LUT cells of the synthesised netlist), an Fmax indicator only: no placement,
   no routing, carry chains and DSP / BRAM paths not included.  Beside it the timing
   evidence of :mod:`~.timing` per part and per build: endpoints by logic levels (a
   histogram; CARRY4 counted one level a cell, as Vivado counts), DSP48E1 input,
   multiplier and output registers, block RAM output registers; and an ECP5 place and
   route of :data:`ECP5_PARTS` (nextpnr-ecp5) as a routed cross-check, not Vivado timing.
4. **Memory**: node memory of the shipped forest (used words, allocated words) beside
   the paper's 85 kB, the frame store's size and its external-memory bandwidth.

``python -m tauflow.tools.report sweep`` builds several settings (tree engines,
filter-bank parallelism, number of trees: the first ``k`` trees of the shipped forest)
and writes ``sweep.md`` / ``sweep.json`` and PNG plots of accuracy (Table 1 protocol,
fixed-point model) against resources and frame rate.  Everything here is an estimate
of an FPGA implementation: there is no Vivado on this machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict
from pathlib import Path

from . import render
from .accuracy import accuracy, truncated_forest
from .memory import memory
from . import timing
from .ecp5 import ecp5_fmax
from .netlist import TOP, core_netlist, part_top, stage_sources
from .synthesis import (DEVICES, NARROW_MUX_PARTS, SCRIPT, SCRIPT_NARROW_MUX, synthesize_core,
                        utilisation, yosys_version)
from .throughput import frame_cycles, frame_rates, simulate, stage_cycles

__all__ = ['DEFAULT_ROUTE', 'SWEEP', 'ECP5_PARTS', 'ecp5_crosscheck', 'build_entry', 'report', 'sweep', 'main']


#: Which synthesis route ``make report`` takes: the parts one by one, summed, because the
#: whole default core in one run overruns the WebAssembly Yosys (``full.json`` and the
#: README record the attempts).
DEFAULT_ROUTE = "stages"

#: Parts of the default build placed and routed on an ECP5 as a cross-check of the
#: logic levels (mid-sized stages: a few minutes of nextpnr each).
ECP5_PARTS = ("temporal", "dog")


def ecp5_crosscheck(text: str, *, cache: Path, parts=ECP5_PARTS, freq_mhz: float = 150.0,
                    timeout: float | None = None, log=print) -> dict:
    """Routed Fmax of ``parts`` (short names of :func:`stage_sources`) of the core whose
    RTLIL is ``text`` on the ECP5 (:func:`~.ecp5.ecp5_fmax`); a part that fails, or no
    nextpnr, is recorded with its error rather than raised."""
    src = stage_sources(text)
    rows = []
    for short in parts:
        full = f"{TOP}.pipeline.{short}"
        if full not in src:
            rows.append({"part": short, "error": "no such part in this build"})
            continue
        try:
            r = ecp5_fmax(src[full], top=part_top(full), name=f"ecp5-{short}",
                                 cache=cache, freq_mhz=freq_mhz, timeout=timeout)
        except RuntimeError as e:
            rows.append({"part": short, "error": str(e).split("\n")[0]})
            log(f"  ECP5 {short}: {rows[-1]['error']}")
            continue
        rows.append({"part": short} | r)
        clocks = ", ".join(f"{c} {f:.1f}" for c, f in r["fmax_mhz"].items()) or "no clock"
        log(f"  ECP5 {short}: routed {clocks} MHz, target {freq_mhz:g} ({r['seconds']:.0f} s"
            f"{', cached' if r['cached'] else ''})")
    return {"rows": rows, "text": (
        "Yosys `synth_ecp5` and nextpnr-ecp5 (yowasp) place and route each part on its own, "
        "out of context, on a Lattice LFE5UM5G-85F speed grade 8, and report the routed "
        "clock. A different architecture (4-input LUTs, 18x18 multipliers, another "
        "router): it shows whether a part's logic depth routes at the build's clock on an "
        "open flow, it is **not Xilinx timing and not Vivado**, which does not exist on "
        "this machine.")}


def report(*, out: Path, width: int = 320, height: int = 240,
           route: str = DEFAULT_ROUTE, stores=("ddr", "onchip"), sim: bool = True,
           sim_frames_n: int = 3, sim_store: str = "ddr", sim_size=None,
           timeout: float | None = None, cfg=None, forest=None, build=None, fast=None,
           builds=(), ecp5: bool = True, jobs: int = 1, log=print) -> dict:
    """Build, synthesise and simulate the core; write ``report.md`` and ``report.json``
    into ``out`` and return the report.  Default: the default configuration, the shipped
    forest, ``BUILDS["default"]`` (and ``BUILDS["fast"]``'s schedule beside its rates when
    ``builds``, each synthesised and simulated at its target, leaves it out).  The
    simulation runs the ``sim_store`` variant (the default build's DDR store: the
    Verilator testbench answers ``m_axi`` from its memory model).  ``ecp5``: the ECP5
    place-and-route cross-check of :data:`ECP5_PARTS` (on the first row's netlist, per
    stage route only).  ``jobs``: Yosys runs at a time (:func:`~.synthesis.synthesize_core`)."""
    from tauflow.model.config import DEFAULT
    from tauflow.model.fixed import FixedModel
    from tauflow.model.forest import load_default

    from tauflow.rtl.pipeline import BUILDS
    cfg = DEFAULT if cfg is None else cfg
    forest = load_default(cfg) if forest is None else forest
    base = BUILDS["default"] if build is None else build
    # The fast build's schedule beside the default's rates, unless it is simulated below.
    fast = (BUILDS["fast"] if fast is None and build is None and "fast" not in builds
            else fast)
    out.mkdir(parents=True, exist_ok=True)
    rows, secs, ecp5_res = [], [], None
    for store in stores:
        b = base.replace(frame_store=store)
        t0 = time.monotonic()
        text = core_netlist(cfg, forest, b, width, height, cache=out / "netlist")
        log(f"  RTLIL {store}: {len(text):,} bytes ({time.monotonic() - t0:.0f} s)")
        t0 = time.monotonic()
        try:
            syn = synthesize_core(text, name=f"{b.name}-{cfg.name}-{store}-{width}x{height}",
                                  cache=out / "synth", route=route, timeout=timeout,
                                  jobs=jobs, log=log)
        except RuntimeError as e:
            if route == "full":
                _write_full(out, f"did not complete on the {store} build after "
                                 f"{time.monotonic() - t0:.0f} s ({e})".split("\n")[0])
            raise
        if route == "full":
            _write_full(out, f"{syn['seconds']:.0f} s for the whole flattened core "
                             f"({store} build, {cfg.name} configuration, {width}x{height})")
        secs.append(syn["seconds"])
        rows.append({"build": b.name, "frame_store": store, "resources": syn["resources"],
                     "lut_depth": syn["lut_depth"], "deepest": syn["deepest"],
                     "route": syn["route"], "synth_seconds": syn["seconds"],
                     "timing": timing.merge(v.get("timing") for v in syn["parts"].values()),
                     "parts": {k: {"resources": v["resources"], "lut_depth": v["lut_depth"],
                                   "timing": v.get("timing"),
                                   "seconds": v["seconds"], "hash": v["hash"]}
                               for k, v in syn["parts"].items()} if route == "stages" else {}})
        if ecp5 and route == "stages" and ecp5_res is None:
            ecp5_res = ecp5_crosscheck(text, cache=out / "synth", timeout=timeout, log=log)
            ecp5_res["build"] = f"{b.name}, frame store {store}"
    route_text = ("whole core flattened in one Yosys run" if route == "full" else
                  "per stage: each pipeline stage (and the register block, and the glue "
                  "logic of the top and pipeline modules) synthesised on its own and the "
                  "counts summed; no optimisation across stage boundaries")
    time_text = (f"{' + '.join(f'{s:.0f} s' for s in secs)} of Yosys for the rows above "
                 "(per row the sum over its parts; parts shared by both rows are "
                 "synthesised once, then read from the cache)")
    full = _full_record(out)
    if full and route != "full":
        time_text += f". Whole-core synthesis: {full}"
    sim_res, rates = None, None
    sb = base.replace(frame_store=sim_store)
    st = stage_cycles(cfg, sb, width, height)
    if sim:
        sw, sh = sim_size or (width, height)
        sim_res = simulate(cfg, forest, sb, sw, sh, frames=sim_frames_n, log=log)
        sim_res["frame_store"] = sim_store
        rates = frame_rates(cfg, sb, sim_res, fast=fast)
    model_fps = rates["rows"][0]["fps"] if rates else cfg.fps
    model = FixedModel(cfg, forest)
    mem = memory(cfg, model, width, height, cfg.fps, out)
    rd, wr = mem["ddr_bytes_per_pixel"]["read"], mem["ddr_bytes_per_pixel"]["write"]
    rep = {
        "generated": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "config": cfg.name, "width": width, "height": height, "build": base.name,
        "clock_mhz": base.clock_mhz, "yosys": yosys_version(), "script": SCRIPT,
        "script_narrow_mux": {"parts": NARROW_MUX_PARTS.pattern, "script": SCRIPT_NARROW_MUX},
        "devices": DEVICES, "synthesis": {"route": route, "route_text": route_text,
                                          "time_text": time_text, "seconds": secs,
                                          "full_core": full},
        "resources": rows, "depth_text": render.DEPTH_TEXT, "simulation": sim_res,
        "stage_cycles": st, "frame_rates": rates, "rate_text": render.RATE_TEXT,
        "memory": mem, "ecp5": ecp5_res,
        "memory_measured": {"fps": model_fps,
                            "bandwidth": (rd + wr) * width * height * model_fps},
    }
    # The default build's simulation above is the one its builds entry would run again.
    same = (sim_res if sim_res and build is None and sim_store == base.frame_store
            and (sim_res["width"], sim_res["height"]) == (base.target.width,
                                                          base.target.height) else None)
    rep["builds"] = [build_entry(cfg, forest, n, out=out, route=route, sim=sim,
                                 frames=sim_frames_n, timeout=timeout, jobs=jobs, log=log,
                                 simulated=same if n == "default" else None)
                     for n in builds]
    (out / "report.json").write_text(json.dumps(rep, indent=1, default=str) + "\n")
    (out / "report.md").write_text(render.markdown(rep))
    return rep


#: A 64-bit AXI HP port of the Zynq at 150 MHz: the frame store's bandwidth is quoted as a
#: fraction of it.
HP_PORT_BYTES_S = 8 * 150e6


def build_entry(cfg, forest, build, *, out: Path, route: str = DEFAULT_ROUTE,
                sim: bool = True, frames: int = 3, timeout: float | None = None,
                jobs: int = 1, log=print, simulated: dict | None = None) -> dict:
    """One build (a :class:`~tauflow.rtl.pipeline.Build` or the name of one of
    :data:`~tauflow.rtl.pipeline.BUILDS`) at its target's frame size:
    resources (per-stage synthesis), cycles per pixel (simulated over ``frames`` whole
    frames in the Verilator-only testbench, else the schedule, ``simulated`` false),
    fps at the build's clock, latency, frame-store bandwidth and the LUT depth.
    ``simulated``: a :func:`~.throughput.simulate` result of this build at its target size
    to use instead of simulating it again."""
    from tauflow.rtl.ddr_history import DdrHistory
    from tauflow.rtl.pipeline import BUILDS
    b = BUILDS[build] if isinstance(build, str) else build
    cfg = b.config(cfg)                  # the build's probe grid and order
    name = b.name
    w, h = b.target.width, b.target.height
    t0 = time.monotonic()
    text = core_netlist(cfg, forest, b, w, h, cache=out / "netlist")
    log(f"  RTLIL {name} {w}x{h}: {len(text):,} bytes ({time.monotonic() - t0:.0f} s)")
    syn = synthesize_core(text, name=f"{b.name}-{cfg.name}-{b.frame_store}-{w}x{h}",
                          cache=out / "synth", route=route, timeout=timeout, jobs=jobs,
                          log=log)
    res = syn["resources"]
    z = utilisation(res, "XC7Z045")
    schedule = max(stage_cycles(cfg, b, w, h).values())
    entry = {"name": name, "width": w, "height": h, "stride": cfg.stride,
             "clock_mhz": b.clock_mhz, "target_fps": b.target.fps, "budget": b.budget,
             "frame_store": b.frame_store, "schedule_cycles_per_pixel": schedule,
             "lut": res["LUT"], "ff": res["FF"], "dsp": res["DSP48E1"],
             "ramb36": res["RAMB36"],
             "xc7z045_percent": {"lut": z["LUT"], "ff": z["FF"], "dsp": z["DSP48E1"],
                                 "ramb36": z["RAMB36"]},
             "lut_depth": syn["lut_depth"], "deepest": syn["deepest"],
             "timing": timing.merge(v.get("timing") for v in syn["parts"].values()),
             "parts": {k: {"resources": v["resources"], "lut_depth": v["lut_depth"],
                           "timing": v.get("timing")}
                       for k, v in syn["parts"].items()}}
    if sim:
        s = simulated or simulate(cfg, forest, b, w, h, frames=frames, log=log)
        frames = s["frames"]
        cpf = sum(s["cycles_per_frame"]) / len(s["cycles_per_frame"])
        entry.update(simulated=True, frames_simulated=frames,
                     cycles_per_frame=s["cycles_per_frame"],
                     cycles_per_pixel=cpf / (w * h), fps=b.clock_mhz * 1e6 / cpf,
                     latency_cycles=s["latency_cycles"], sim_khz=s["sim_khz"])
    else:
        entry.update(simulated=False, cycles_per_pixel=schedule,
                     fps=b.clock_mhz * 1e6 / (schedule * w * h))
    rd, wr = DdrHistory.bytes_per_pixel(cfg)
    bw = (rd + wr) * w * h * entry["fps"] if b.frame_store == "ddr" else 0.0
    entry.update(ddr_bytes_s=bw, ddr_hp_port_fraction=bw / HP_PORT_BYTES_S,
                 meets_target=entry["fps"] >= b.target.fps,
                 within_80_percent=all(v <= 80.0 for v in entry["xc7z045_percent"].values()))
    return entry


def _write_full(out: Path, text: str) -> None:
    p = Path(out) / "full.json"
    rec = json.loads(p.read_text()) if p.exists() else {}
    rec.setdefault("history", []).append(text)
    rec["text"] = text
    p.write_text(json.dumps(rec, indent=1) + "\n")


def _full_record(out: Path) -> str:
    """What ``--synth full`` recorded about the whole-core synthesis (``full.json``)."""
    p = Path(out) / "full.json"
    if not p.exists():
        return ""
    return json.loads(p.read_text()).get("text", "")


#: The sweep's settings: (label, build changes, trees).  Parallelism changes leave the
#: results bit-identical (the accuracy is the default's); trees are the first k of the
#: shipped forest (a real accuracy change, no retraining).
SWEEP = [
    ("default", {}, 20),
    ("10 trees", {}, 10),
    ("5 trees", {}, 5),
    ("2 walkers, 4 temporal mults", {"walkers": 2, "temporal_mults": 4}, 20),
    ("2x banks", {"temporal_mults": 4, "spatial_cycles": 41, "feature_cycles": 30,
                  "walkers": 2}, 20),
]


def sweep(*, out: Path, width: int = 320, height: int = 240, store: str = "ddr",
          points=SWEEP, images=None, timeout: float | None = None, log=print,
          forest=None, fill_rows: float | None = None, reference: Path | None = None,
          jobs: int = 1) -> dict:
    """Resources (per-stage synthesis), frame rate (schedule with the spatial stage's
    fill; :func:`frame_cycles`) and Table 1 accuracy (fixed model) of each point; writes
    ``sweep.md``, ``sweep.json`` and ``sweep_*.png`` into ``out``.  ``reference``: a
    ``make eval`` ``flow.json`` quoted beside a sweep on fewer images."""
    from tauflow.model.config import DEFAULT
    from tauflow.model.forest import load_default

    from tauflow.rtl.pipeline import BUILDS
    forest = load_default(DEFAULT) if forest is None else forest
    out.mkdir(parents=True, exist_ok=True)
    if fill_rows is None:
        prev = out / "report.json"
        fill_rows = 0.0
        if prev.exists():
            fr = json.loads(prev.read_text()).get("frame_rates")
            if fr:
                fill_rows = fr["fill_rows"]
    ks = sorted({k for _, _, k in points}, reverse=True)
    acc = accuracy(forest, ks, images=images, log=log)
    rows = []
    for label, changes, k in points:
        f = truncated_forest(forest, k) if k != forest.n_trees else forest
        cfg = f.config
        build = BUILDS["default"].replace(name=f"sweep-{label.replace(' ', '')}",
                                          frame_store=store, **changes)
        text = core_netlist(cfg, f, build, width, height, cache=out / "netlist")
        syn = synthesize_core(text, name=f"sweep-{k}t-{store}-{width}x{height}",
                              cache=out / "synth", route="stages", timeout=timeout,
                              jobs=jobs, log=log)
        st = stage_cycles(cfg, build, width, height)
        cyc = frame_cycles(cfg, build, width, height, fill_rows)
        rows.append({"label": label, "trees": k, "build": asdict(build),
                     "resources": syn["resources"], "lut_depth": syn["lut_depth"],
                     "stage_cycles": st, "cycles_per_pixel": cyc / (width * height),
                     "fps": build.clock_mhz * 1e6 / cyc, "mae": acc[k]["global"],
                     "average": render.terms_text(cfg),
                     "mae_patterns": acc[k], "synth_seconds": syn["seconds"]})
        log(f"  {label}: LUT {syn['resources']['LUT']:,} DSP {syn['resources']['DSP48E1']} "
            f"RAMB36 {syn['resources']['RAMB36']:g}, {rows[-1]['fps']:.1f} fps, "
            f"MAE {acc[k]['global']:.4f}")
        # Written after every point: a sweep cut short keeps what it measured.
        res = {"generated": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
               "width": width, "height": height, "frame_store": store,
               "fill_rows": fill_rows, "images": ", ".join(images) if images else "all 12",
               "rows": rows, "planned": [p[0] for p in points]}
        (out / "sweep.json").write_text(json.dumps(res, indent=1, default=str) + "\n")
        (out / "sweep.md").write_text(render.sweep_markdown(res, reference))
        render.sweep_plots(res, out)
    return res


def _ints(text: str, name: str) -> list[int]:
    try:
        v = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{name} wants comma-separated integers, got {text!r}") from None
    if not v or min(v) < 0:
        raise ValueError(f"{name} wants integers >= 0, got {text!r}")
    return v


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--sim-size wants WxH, got {text!r}") from None
    return w, h


def _print_build(n: str, e: dict) -> None:
    """One line of a synthesised build's totals and timing evidence."""
    t, z = e["timing"], e["xc7z045_percent"]
    lv = t["levels"]
    deep = sum(v for k, v in lv["histogram"].items() if int(k) >= 10)
    print(f"build {n} {e['width']}x{e['height']}: LUT {e['lut']:,} "
          f"({z['lut']:.1f}%), FF {e['ff']:,} ({z['ff']:.1f}%), DSP48E1 "
          f"{e['dsp']} ({z['dsp']:.1f}%), RAMB36 {e['ramb36']:g} "
          f"({z['ramb36']:.1f}%); DSP48E1 fully pipelined "
          f"{t['dsp']['fully_pipelined']} of {t['dsp']['count']}; block RAM "
          f"ports registered {t['bram']['fabric_reg'] + t['bram']['do_reg']} of "
          f"{t['bram']['ports_used']}; LUT levels at most {lv['lut_max']} "
          f"({lv['max']} with CARRY4), {deep / lv['endpoints']:.1%} of "
          f"{lv['endpoints']:,} endpoints at 10 or more")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tauflow.tools.report", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("what", nargs="?", default="report",
                   choices=["report", "sweep", "throughput", "builds"],
                   help="report (default), sweep, throughput: simulate each of --builds at "
                        "its target size (or --sim-size) only, at each --mem-latency (no "
                        "synthesis; writes throughput.json), or "
                        "builds: synthesise (and, without --no-sim, simulate) each of "
                        "--builds at its target size, with --ecp5-parts routed on the ECP5 "
                        "(writes builds.json)")
    p.add_argument("--out", default="build/report",
                   help="output folder (default build/report, under the current folder)")
    p.add_argument("--synth", choices=["stages", "full"], default=DEFAULT_ROUTE,
                   help=f"synthesis route (default {DEFAULT_ROUTE})")
    p.add_argument("--frames", type=int, default=4,
                   help="frames to simulate (default 4: cycles per frame are measured "
                        "between the results' frame starts, so 3 whole frames)")
    p.add_argument("--no-sim", action="store_true", help="skip the simulation")
    p.add_argument("--sim-size", default=None,
                   help="simulated core frame WxH (default the report's frame, 320x240; "
                        "other sizes give the 320x240 figures from the measured per-frame "
                        "fill, see frame_rates)")
    p.add_argument("--mem-latency", default="0",
                   help="throughput: cycles the testbench memory adds to every read burst "
                        "and write response, comma-separated values simulated one after "
                        "the other (DDR builds; default 0)")
    p.add_argument("--ddr-slots", type=int, default=None,
                   help="throughput: simulate the builds with this many DDR history slots "
                        "(Build.ddr_slots) instead of their own")
    p.add_argument("--builds", default=None,
                   help="named builds of the builds table, each at its target frame size "
                        "(comma-separated; default every build of BUILDS; '' for none)")
    p.add_argument("--store", choices=["ddr", "onchip", "both"], default="both",
                   help="frame store(s) of the report's rows (default both)")
    p.add_argument("--images", type=int, help="sweep: first N Table 1 images only")
    p.add_argument("--timeout", type=float, help="seconds allowed per Yosys run")
    p.add_argument("--jobs", type=int, default=1,
                   help="Yosys runs at a time (default 1; `make report` passes JOBS, 2)")
    p.add_argument("--ecp5-parts", default="",
                   help="builds: parts (short names, comma-separated) of each build to place "
                        "and route on the ECP5 at the build's clock (default none)")
    p.add_argument("--ecp5-only", action="store_true",
                   help="builds: route only the --ecp5-parts (no Xilinx synthesis, no "
                        "simulation)")
    p.add_argument("--no-ecp5", action="store_true",
                   help="skip the ECP5 place-and-route cross-check of ECP5_PARTS")
    p.add_argument("--reference", default="build/eval/flow.json",
                   help="sweep: the `make eval` flow.json quoted beside a run on fewer images")
    a = p.parse_args(argv)
    from tauflow.rtl.pipeline import BUILDS
    names = list(BUILDS) if a.builds is None else [n for n in a.builds.split(",") if n]
    unknown = [n for n in names if n not in BUILDS]
    if unknown:
        print(f"tauflow report: no build named {', '.join(unknown)} "
              f"(builds: {', '.join(BUILDS)})", file=sys.stderr)
        return 2
    out = Path(a.out)
    t0 = time.monotonic()
    try:
        if a.what == "throughput":
            from tauflow.model.config import DEFAULT
            from tauflow.model.forest import load_default
            forest = load_default(DEFAULT)
            runs = {}
            lats = _ints(a.mem_latency, "--mem-latency")
            for n in names:
                b = BUILDS[n]
                if a.ddr_slots is not None:
                    b = b.replace(ddr_slots=a.ddr_slots)
                w, h = _size(a.sim_size) if a.sim_size else (b.target.width, b.target.height)
                at = f"{w}x{h}" + ("" if (w, h) == (b.target.width, b.target.height) else
                                   f" (not the target's {b.target.width}x{b.target.height})")
                if lats != [0] and b.frame_store != "ddr":
                    raise ValueError(f"--mem-latency: build {n} has no external frame store")
                base = exe = None
                for lat in lats:
                    r = simulate(DEFAULT, forest, b, w, h, frames=a.frames, mem_latency=lat,
                                 exe=exe)
                    exe = r["exe"]
                    runs[n if lats == [0] else f"{n}@{lat}"] = r
                    cpf = sum(r["cycles_per_frame"]) / len(r["cycles_per_frame"])
                    base = base or r["cycles_per_pixel"]
                    mem = (f", {b.ddr_slots} DDR slots, memory latency {lat} cycles "
                           f"({r['cycles_per_pixel'] / base:.3f}x of {lats[0]})"
                           if len(lats) > 1 else "")
                    print(f"build {n} {at}: {r['cycles_per_pixel']:.3f} cycles/pixel over "
                          f"{len(r['cycles_per_frame'])} whole frames ({a.frames} simulated), "
                          f"{b.clock_mhz * 1e6 / cpf:.1f} fps at {b.clock_mhz:g} MHz (target "
                          f"{b.target.fps:g}); latency {r['latency_cycles']:,} cycles{mem}")
            out.mkdir(parents=True, exist_ok=True)
            (out / "throughput.json").write_text(json.dumps(runs, indent=1))
            print(f"{out}/throughput.json")
        elif a.what == "builds":
            from tauflow.model.config import DEFAULT
            from tauflow.model.forest import load_default
            forest = load_default(DEFAULT)
            rec = {}
            parts = tuple(x for x in a.ecp5_parts.split(",") if x)
            if a.ecp5_only and not parts:
                raise ValueError("--ecp5-only needs --ecp5-parts")
            for n in names:
                if a.ecp5_only:
                    e = rec[n] = {"name": n}
                else:
                    e = rec[n] = build_entry(DEFAULT, forest, n, out=out, route=a.synth,
                                             sim=not a.no_sim, frames=a.frames,
                                             timeout=a.timeout, jobs=a.jobs)
                    _print_build(n, e)
                if parts:
                    b = BUILDS[n]
                    text = core_netlist(DEFAULT, forest, b, b.target.width, b.target.height,
                                        cache=out / "netlist")
                    print(f"build {n}: ECP5 routes at {b.clock_mhz:g} MHz")
                    e["ecp5"] = ecp5_crosscheck(text, cache=out / "synth", parts=parts,
                                                freq_mhz=b.clock_mhz, timeout=a.timeout)
            out.mkdir(parents=True, exist_ok=True)
            (out / "builds.json").write_text(json.dumps(rec, indent=1, default=str))
            print(f"{out}/builds.json")
        elif a.what == "sweep":
            from tauflow.model.evaluate import EVAL_IMAGES
            imgs = list(EVAL_IMAGES[: a.images]) if a.images else None
            res = sweep(out=out, images=imgs, timeout=a.timeout, reference=Path(a.reference),
                        jobs=a.jobs)
            print(render.sweep_markdown(res, Path(a.reference)))
        else:
            stores = ("ddr", "onchip") if a.store == "both" else (a.store,)
            print(f"make report: synthesis route '{a.synth}' "
                  f"({'whole core, one Yosys run' if a.synth == 'full' else 'per stage, summed'})")
            sim_size = _size(a.sim_size) if a.sim_size else None
            rep = report(out=out, route=a.synth, stores=stores, sim=not a.no_sim,
                         sim_frames_n=a.frames, sim_size=sim_size, timeout=a.timeout,
                         builds=tuple(names), jobs=a.jobs,
                         ecp5=not a.no_ecp5)
            print(render.table(rep))
            print(f"{out}/report.md, report.json ({time.monotonic() - t0:.0f} s)")
    except (RuntimeError, ValueError, OSError) as e:
        print(f"tauflow report: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
