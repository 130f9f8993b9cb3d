"""The report's and the sweep's Markdown, terminal table and plots (no measurement here)."""

from __future__ import annotations

import json
from pathlib import Path

from .synthesis import DEVICES, utilisation

__all__ = ['resource_rows', 'markdown', 'builds_markdown', 'timing_markdown', 'ecp5_markdown', 'table', 'DEPTH_TEXT', 'RATE_TEXT', 'terms_text', 'sweep_markdown', 'sweep_plots']


def _fmt(v, nd=1):
    return f"{v:,.{nd}f}" if isinstance(v, float) and v % 1 else f"{int(v):,}"


def resource_rows(label: str, res: dict) -> list[str]:
    z, k = utilisation(res, "XC7Z045"), utilisation(res, "XC7K325T")
    return [
        f"| {label} | LUT (all) | {res['LUT']:,} | {z['LUT']:.1f}% | {k['LUT']:.1f}% |",
        f"| | of which LUT as memory (LUTRAM {res['LUTRAM_cells']:,} cells, SRL) | "
        f"{res['LUT_memory']:,} | {z['LUT_memory']:.1f}% | {k['LUT_memory']:.1f}% |",
        f"| | FF | {res['FF']:,} | {z['FF']:.1f}% | {k['FF']:.1f}% |",
        f"| | DSP48E1 | {res['DSP48E1']:,} | {z['DSP48E1']:.1f}% | {k['DSP48E1']:.1f}% |",
        f"| | RAMB36E1 + RAMB18E1 / 2 ({res['RAMB36E1']:,} + {res['RAMB18E1']:,} / 2) | "
        f"{res['RAMB36']:g} | {z['RAMB36']:.1f}% | {k['RAMB36']:.1f}% |",
    ]


def markdown(rep: dict) -> str:
    L = ["# tauflow core: synthesis, throughput and memory report", "",
         f"Generated {rep['generated']} by `make report` (`python -m tauflow.tools.report`). "
         f"Configuration `{rep['config']}`, core frame {rep['width']}x{rep['height']}, "
         f"build `{rep['build']}` ({rep['clock_mhz']:g} MHz target).", "",
         "**Every figure here is an estimate.** Resources are Yosys "
         f"{rep['yosys']} `synth_xilinx -family xc7` cell counts, not Vivado's; there "
         "is no placement or routing, so no timing closure either.", "",
         "## Resources", ""]
    syn = rep["synthesis"]
    L.append(f"Route: **{syn['route_text']}**")
    L += ["", "| build | resource | count | XC7Z045 (ZC706) | XC7K325T (KC705) |",
          "| --- | --- | ---: | ---: | ---: |"]
    for row in rep["resources"]:
        L += resource_rows(f"{row['build']}, frame store {row['frame_store']}", row["resources"])
    L += ["", "Capacities: " + "; ".join(
        f"{d}: {c['LUT']:,} LUT, {c['FF']:,} FF, {c['DSP48E1']} DSP48E1, {c['RAMB36']} RAMB36"
        for d, c in DEVICES.items()) + ".", ""]
    for row in rep["resources"]:
        if row.get("parts"):
            L += [f"Per part ({row['frame_store']} frame store; Yosys seconds):", "",
                  "| part | LUT | LUT as memory | FF | DSP48E1 | RAMB36 eq. | LUT depth | s |",
                  "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
            for name, p in row["parts"].items():
                r = p["resources"]
                L.append(f"| {name} | {r['LUT']:,} | {r['LUT_memory']:,} | {r['FF']:,} | "
                         f"{r['DSP48E1']} | {r['RAMB36']:g} | {p['lut_depth'] or '-'} | "
                         f"{p['seconds']:.0f} |")
            L.append("")
        if row["resources"]["unknown"]:
            L += [f"Other cells ({row['frame_store']}): {row['resources']['unknown']}", ""]
    L += [f"Synthesis time: {syn['time_text']}", ""]
    L += ["## Logic depth (Fmax indicator)", ""]
    for row in rep["resources"]:
        L.append(f"- {row['frame_store']} frame store: longest chain of LUTs between "
                 f"registers **{row['lut_depth']} LUT levels** (in part `{row['deepest']}`)")
    L += ["", rep["depth_text"], ""]
    for row in rep["resources"]:
        if row.get("parts"):
            L += timing_markdown(f"{row['build']}, frame store {row['frame_store']}",
                                 row["parts"], row.get("timing"))
    L += ecp5_markdown(rep.get("ecp5"))
    s = rep["simulation"]
    L += ["## Throughput (simulation)", ""]
    if s:
        L += [f"Verilator-only testbench (`sim/tb_core.cpp`), {s['frames']} frames of the "
              f"Army looming sequence at {s['width']}x{s['height']}, no stalls, frame store "
              f"{s['frame_store']}: cycles per frame (between results' start of frame) "
              f"{', '.join(f'{c:,}' for c in s['cycles_per_frame'])}; **"
              f"{s['cycles_per_pixel']:.2f} cycles/pixel**; latency (first pixel in to first "
              f"result out) **{s['latency_cycles']:,} cycles** "
              f"({s['latency_cycles'] / rep['clock_mhz'] / 1e3:.2f} ms at "
              f"{rep['clock_mhz']:g} MHz). Simulation speed {s['sim_khz']:g} kHz "
              f"(build {s['build_seconds']:.0f} s, run {s['run_seconds']:.0f} s).", ""]
        st = rep["stage_cycles"]
        L += ["Schedule (steady state, `make stages`): " + ", ".join(
            f"{k} {_fmt(v, 2)}" for k, v in st.items()) + " cycles/pixel; the measured "
            f"frame takes {rep['frame_rates']['fill_rows']:.1f} rows more than the slowest "
            "stage's cycles per pixel over the frame (per-frame fill and drain, and stalls "
            "between stages).", ""]
        L += ["| camera frame | route | core frame | cycles/frame | limited by | fps | how |",
              "| --- | --- | --- | ---: | --- | ---: | --- |"]
        for r in rep["frame_rates"]["rows"]:
            L.append(f"| {r['camera']} | default build, downsampling {r['downsample']}x, "
                     f"{rep['clock_mhz']:g} MHz | {r['core_frame']} | {r['cycles_per_frame']:,} | "
                     f"{r['limit']} | **{r['fps']:.1f}** | {r['how']} |")
            if "fast" in r:
                f = r["fast"]
                L.append(f"| {r['camera']} | fast build, native, {f['clock_mhz']:g} MHz | "
                         f"{r['camera']} | {f['cycles_per_frame']:,} | {f['slowest']} "
                         f"({f['cycles_per_pixel']:.2f} cycles/pixel) | {f['fps']:.1f} | "
                         "schedule estimate, not simulated |")
        L += ["", rep["rate_text"], ""]
    else:
        L += ["Not run (`--no-sim`).", ""]
    L += builds_markdown(rep.get("builds", []))
    m = rep["memory"]
    L += ["## Memory", "",
          "| quantity | bytes | note |", "| --- | ---: | --- |",
          f"| forest, used node words | {m['forest_used_bytes']:,.0f} | {m['forest_nodes']:,} "
          f"nodes of {m['node_word_bits']} bits, {m['forest_trees']} trees (`forest.json`) |",
          f"| forest, allocated | {m['forest_allocated_bytes']:,.0f} | {m['forest_trees']} x "
          f"{m['forest_words_per_tree']} words (any forest of the configuration fits) |",
          f"| paper's estimate | {m['paper_forest_bytes']:,} | Section 2.3 |",
          f"| frame store on chip | {m['frame_store_onchip_bytes']:,.0f} | (nt - 1) frames "
          f"of 12-bit DoG words |",
          f"| frame store in DDR | {m['frame_store_ddr_bytes']:,} | (nt - 1) frames of "
          f"16-bit words |", "",
          f"DDR bandwidth at {rep['width']}x{rep['height']}, {m['ddr_fps']:g} fps: "
          f"{m['ddr_bytes_per_pixel']['read']} B read + {m['ddr_bytes_per_pixel']['write']} B "
          f"written per pixel = **{m['ddr_bandwidth_bytes_s'] / 1e6:.1f} MB/s** "
          f"(`DdrHistory.bytes_per_pixel`); at the measured frame rate "
          f"{rep['memory_measured']['fps']:.1f} fps: "
          f"{rep['memory_measured']['bandwidth'] / 1e6:.1f} MB/s.", ""]
    return "\n".join(L)


def builds_markdown(builds: list[dict]) -> list[str]:
    """The builds table: each named build at its target frame size."""
    if not builds:
        return []
    L = ["## Builds", "",
         "Each named build at its target's frame size; cycles per pixel simulated over "
         "whole frames in the Verilator-only testbench (or, where `simulated` is false, "
         "the schedule of the slowest stage); resources from per-stage Yosys synthesis "
         "(estimates, no Vivado).", "",
         "| build | frame | clock | cycles/pixel | how | fps (target) | Mpixel/s | LUT | FF | "
         "DSP48E1 | RAMB36 | XC7Z045 LUT/FF/DSP/BRAM % | DDR MB/s (HP port %) | LUT depth |",
         "| --- | --- | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | "
         "---: | ---: |"]
    for b in builds:
        z = b["xc7z045_percent"]
        how = (f"simulated, {b['frames_simulated']} frames" if b["simulated"]
               else "schedule")
        L.append(f"| {b['name']} | {b['width']}x{b['height']} | {b['clock_mhz']:g} MHz | "
                 f"{b['cycles_per_pixel']:.2f} | {how} | **{b['fps']:.1f}** "
                 f"({b['target_fps']:g}) | {b['fps'] * b['width'] * b['height'] / 1e6:.1f} | "
                 f"{b['lut']:,} | {b['ff']:,} | {b['dsp']} | {b['ramb36']:g} | "
                 f"{z['lut']:.1f} / {z['ff']:.1f} / {z['dsp']:.1f} / {z['ramb36']:.1f} | "
                 f"{b['ddr_bytes_s'] / 1e6:.0f} ({100 * b['ddr_hp_port_fraction']:.0f}%) | "
                 f"{b['lut_depth']} |")
    L.append("")
    for b in builds:
        L += timing_markdown(f"build {b['name']}", b.get("parts", {}), b.get("timing"))
    return L


#: Logic-level bins of the timing table (upper bound inclusive; the last is open).
LEVEL_BINS = ((0, 2), (3, 4), (5, 6), (7, 8), (9, 10), (11, None))


def _timing_cells(t: dict | None) -> str:
    if not t:
        return "| - " * (len(LEVEL_BINS) + 6) + "|"
    lv, d, b = t["levels"], t["dsp"], t["bram"]
    h = {int(k): v for k, v in lv["histogram"].items()}
    bins = [sum(v for k, v in h.items() if k >= lo and (hi is None or k <= hi))
            for lo, hi in LEVEL_BINS]
    dsp = (f"{d['count']}: A {d['areg']} B {d['breg']} M {d['mreg']} P {d['preg']}; "
           f"**{d['fully_pipelined']}** full" if d.get("count") else "-")
    bram = (f"{b['ports_used']}: {b['do_reg']} / {b['fabric_reg']} / **{b['unregistered']}**"
            if b.get("ports_used") else "-")
    return (f"| {lv['endpoints']:,} | " + " | ".join(f"{n:,}" if n else "" for n in bins)
            + f" | **{lv['max']}** | {lv['lut_max']} | {lv['ports_max']} | {dsp} | {bram} |")


def timing_markdown(title: str, parts: dict, total: dict | None) -> list[str]:
    """One table of timing evidence for a build: per part the endpoints (flip-flops, DSP,
    block RAM, LUT RAM writes) by logic levels on their deepest path, the maximum
    (Vivado's count, CARRY4 one level each) and LUT / MUXF levels only, the deepest
    path to an output port, the DSP48E1 registers and the block RAM outputs
    (:func:`~.timing.analyse`)."""
    if not any(p.get("timing") for p in parts.values()):
        return []
    head = " | ".join(f"{lo}-{hi}" if hi is not None else f"{lo}+" for lo, hi in LEVEL_BINS)
    L = [f"**Timing evidence, {title}** (Yosys's xc7 mapping, not Vivado timing): "
         "endpoints by logic levels on their deepest path (LUT, MUXF7/8 and CARRY4 one "
         "level each, as Vivado counts; *LUT only* leaves CARRY4 out; *to port* is half a "
         "path, it continues in the next part); DSP48E1 with A / B input, M and P "
         "registers, *full*: multipliers with inputs registered (in the DSP or straight "
         "from flip-flops), MREG and PREG; block RAM read outputs: in DO_REG / into "
         "flip-flops / **into logic**.", "",
         f"| part | endpoints | {head} | max | LUT only | to port | DSP48E1 | "
         "BRAM outputs reg / FF / logic |",
         "| --- | ---: | " + "---: | " * len(LEVEL_BINS) + "---: | ---: | ---: | --- | --- |"]
    for name, p in parts.items():
        L.append(f"| {name} " + _timing_cells(p.get("timing")))
    if total:
        L.append("| **all parts** " + _timing_cells(total))
    L.append("")
    return L


def ecp5_markdown(ecp5: dict | None) -> list[str]:
    """The ECP5 cross-check: routed Fmax of a few parts on another architecture."""
    if not ecp5:
        return []
    L = ["### ECP5 routed Fmax, a cross-check (not Xilinx/Vivado timing)", "",
         ecp5["text"], ""]
    if ecp5.get("rows"):
        L += ["| part | device | target | routed Fmax | ECP5 cells (LUT4 / FF / MULT18 / "
              "DP16KD) | s |", "| --- | --- | ---: | ---: | --- | ---: |"]
        for r in ecp5["rows"]:
            c = r.get("cells", {})
            f = ", ".join(f"{k} {v:.1f} MHz" for k, v in r.get("fmax_mhz", {}).items()) \
                or r.get("error", "-")
            L.append(f"| {r['part']} | {r.get('device', '-')} | {r.get('target_mhz', 0):g} MHz "
                     f"| **{f}** | {c.get('LUT4', 0):,} / {c.get('TRELLIS_FF', 0):,} / "
                     f"{c.get('MULT18X18D', 0)} / {c.get('DP16KD', 0)} | "
                     f"{r.get('seconds', 0):.0f} |")
        L.append("")
    return L


def table(rep: dict) -> str:
    lines = [f"tauflow core report ({rep['width']}x{rep['height']}, build {rep['build']}, "
             f"{rep['clock_mhz']:g} MHz; estimates: Yosys synth_xilinx, no Vivado)",
             f"synthesis: {rep['synthesis']['route_text']}"]
    hdr = f"  {'frame store':<12} {'LUT':>8} {'LUTmem':>7} {'FF':>8} {'DSP':>5} {'RAMB36':>7}" \
          f"   {'XC7Z045 LUT/FF/DSP/BRAM %':<28} {'XC7K325T LUT/FF/DSP/BRAM %':<28} depth"
    lines.append(hdr)
    for row in rep["resources"]:
        r = row["resources"]
        z, k = utilisation(r, "XC7Z045"), utilisation(r, "XC7K325T")
        pz = "/".join(f"{z[x]:.1f}" for x in ("LUT", "FF", "DSP48E1", "RAMB36"))
        pk = "/".join(f"{k[x]:.1f}" for x in ("LUT", "FF", "DSP48E1", "RAMB36"))
        lines.append(f"  {row['frame_store']:<12} {r['LUT']:>8,} {r['LUT_memory']:>7,} "
                     f"{r['FF']:>8,} {r['DSP48E1']:>5} {r['RAMB36']:>7g}   {pz:<28} {pk:<28} "
                     f"{row['lut_depth']}")
    s = rep["simulation"]
    if s:
        lines.append(f"simulation: {s['cycles_per_pixel']:.2f} cycles/pixel, latency "
                     f"{s['latency_cycles']:,} cycles ({s['frames']} frames "
                     f"{s['width']}x{s['height']})")
        for r in rep["frame_rates"]["rows"]:
            t = f"  {r['camera']:>9}: default build (downsample {r['downsample']}x) " \
                f"{r['fps']:6.1f} fps [{r['limit']}]"
            if "fast" in r:
                t += f"; fast build native {r['fast']['fps']:.1f} fps (schedule)"
            lines.append(t)
    for b in rep.get("builds", []):
        z = b["xc7z045_percent"]
        lines.append(f"build {b['name']:<8} {b['width']}x{b['height']} {b['clock_mhz']:g} MHz: "
                     f"{b['cycles_per_pixel']:.2f} cycles/pixel "
                     f"({'simulated' if b['simulated'] else 'schedule'}) -> {b['fps']:.1f} fps "
                     f"(target {b['target_fps']:g}); XC7Z045 LUT/FF/DSP/BRAM "
                     f"{z['lut']:.1f}/{z['ff']:.1f}/{z['dsp']:.1f}/{z['ramb36']:.1f} %")
    m = rep["memory"]
    lines.append(f"memory: forest {m['forest_used_bytes']:,.0f} B used / "
                 f"{m['forest_allocated_bytes']:,.0f} B allocated (paper 85 kB); frame store "
                 f"{m['frame_store_onchip_bytes']:,.0f} B on chip / "
                 f"{m['frame_store_ddr_bytes']:,} B DDR; DDR {m['ddr_bandwidth_bytes_s'] / 1e6:.1f}"
                 f" MB/s at {m['ddr_fps']:g} fps")
    return "\n".join(lines)


DEPTH_TEXT = (
    "Yosys `ltp -noff` over the LUT cells of the synthesised netlist: the most LUTs in a "
    "row with no register between them. Not a timing analysis: carry chains (CARRY4), "
    "wide multiplexers (MUXF7/8), DSP48E1 and block RAM paths, fan-out and routing are "
    "left out, and Yosys's mapping is not Vivado's. As a rule of thumb for a 7-series -2 "
    "part, a LUT level with its local routing costs roughly 0.5-0.7 ns, so 150 MHz "
    "(6.67 ns, of which about 1.5 ns go to clock-to-out and setup) allows about 7-10 "
    "LUT levels.")


RATE_TEXT = (
    "How the rates are computed: fps = clock / cycles per frame. At 320x240 the cycles "
    "per frame are the simulated ones. 640x480 and 1280x720 through the downsampling "
    "stage: the core computes a 320x240 (or 320x180 for 16:9) frame, so its cycles are "
    "the simulated ones (or the schedule at 320x180 with the measured fill), while the "
    "camera frame enters at one pixel per cycle at most (`s_axis` carries one 8-bit pixel "
    "per beat): a frame takes max(core cycles, camera pixels) cycles, assuming the frames "
    "come from memory (a VDMA that may pause) rather than straight from a sensor. The "
    "fast build at native size is the schedule of its slowest stage (`make stages`) "
    "plus the same fill, at its own clock: a schedule, not simulated.")


def terms_text(cfg) -> str:
    """The shift-add form of ``1 / n_trees`` (``2^-4 - 2^-6 + ...``) and its gain."""
    from tauflow.model import fixed
    t = fixed.average_terms(cfg)
    txt = " ".join(f"{'+' if sg > 0 else '-'}2^-{e}" for sg, e in t).lstrip("+")
    gain = cfg.n_trees * sum(sg * 2.0**-e for sg, e in t)
    return f"{txt} (gain {gain:.5f})"


def sweep_markdown(res: dict, reference: Path | None = None) -> str:
    """The sweep's Markdown; ``reference``: a ``make eval`` ``flow.json`` whose fixed
    model's global MAE is quoted beside a sweep run on fewer images."""
    L = ["# tauflow core: scalability sweep", "",
         f"Generated {res['generated']}; core frame {res['width']}x{res['height']}, frame "
         f"store {res['frame_store']}. Resources: Yosys synth_xilinx per stage, summed "
         "(estimates). Frame rate: the schedule's slowest stage plus the per-frame "
         f"excess ({res['fill_rows']:.1f} rows, measured on the default build) at each "
         "build's clock: an estimate, not simulated per point. Accuracy: global MAE "
         "(px/frame) of the fixed-point model on the Table 1 protocol "
         f"(Middlebury images: {res['images']}); parallelism changes are bit-identical to "
         "the default (same MAE), tree counts use the first k trees of the shipped forest "
         "(average 1/k as shift-add terms).", "",
         "| setting | trees | walkers | lanes | temporal mults | spatial cycles | feature cycles | "
         "cycles/pixel | fps | LUT | FF | DSP48E1 | RAMB36 | XC7Z045 LUT/DSP/BRAM % | LUT depth "
         "| MAE |",
         "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | "
         "---: | --- | ---: | ---: |"]
    for r in res["rows"]:
        b, x = r["build"], r["resources"]
        z = utilisation(x, "XC7Z045")
        L.append(f"| {r['label']} | {r['trees']} | {b['walkers']} | {b.get('lanes', 1)} | "
                 f"{b['temporal_mults']} | "
                 f"{b['spatial_cycles']} | {b['feature_cycles']} | {r['cycles_per_pixel']:.1f} | "
                 f"{r['fps']:.1f} | {x['LUT']:,} | {x['FF']:,} | {x['DSP48E1']} | {x['RAMB36']:g} | "
                 f"{z['LUT']:.1f}/{z['DSP48E1']:.1f}/{z['RAMB36']:.1f} | {r['lut_depth']} | "
                 f"{r['mae']:.4f} |")
    if reference is not None and Path(reference).exists() and res["images"] != "all 12":
        m = json.loads(Path(reference).read_text())["models"].get("forest (fixed)")
        if m:
            L += ["", f"For reference, `make eval` (all 12 images, `build/eval/flow.json`): "
                      f"the fixed-point model with all 20 trees, global MAE "
                      f"{m['global']['mae']:.4f}."]
    L += ["", "Average over the trees (shift-add, one rounding): " + "; ".join(
        f"{r['trees']} trees {r['average']}" for r in {x['trees']: x for x in res['rows']
                                                         if 'average' in x}.values()), ""]
    return "\n".join(L)


def sweep_plots(res: dict, out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = res["rows"]
    fig, axes = plt.subplots(1, 4, figsize=(16, 4.4))
    panels = [(r_key, f"{label} (Yosys estimate)") for r_key, label in
              (("LUT", "LUTs"), ("DSP48E1", "DSP48E1"), ("RAMB36", "RAMB36 equivalents"))]
    panels.append(("fps", f"frames/s at {res['width']}x{res['height']} (schedule)"))
    for ax, (key, xlabel) in zip(axes, panels):
        for k, r in enumerate(rows):
            x = r["fps"] if key == "fps" else r["resources"][key]
            ax.scatter(x, r["mae"], color=f"C{k}", label=r["label"])
        ax.set_xlabel(xlabel)
        ax.set_ylabel("global MAE (px/frame)")
        ax.grid(alpha=0.3)
        ax.margins(x=0.15, y=0.15)
    # Points of equal accuracy overlap in labels: one legend instead.
    fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center",
               ncol=len(rows), fontsize=8, frameon=False)
    fig.suptitle("tauflow core sweep: accuracy (Table 1 protocol, fixed model) vs "
                 "resources and frame rate")
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(out / "sweep_accuracy.png", dpi=110)
    plt.close(fig)
