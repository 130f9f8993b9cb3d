# amaranth: UnusedElaboratable=no
"""``make report`` (tools/: report, synthesis, netlist, throughput, render): Yosys output parsing, resource and percentage
arithmetic, the cutting of the core into separately synthesised parts, the forest
truncation of the sweep, and the report files on the small configuration.

The Yosys texts below were captured from ``synth_xilinx -family xc7 -flatten -noiopad``
(YoWASP Yosys 0.70) of :class:`Tiny` (a multiplier, an adder, a 1024 x 18 block RAM, a
64 x 8 LUT RAM); :func:`test_synthesize_tiny` synthesises it again.  No full-size
synthesis here: the small core only, through one flattened run.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from amaranth.hdl import Module, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from tauflow.model import fixed
from tauflow.tools import accuracy, netlist, render, report, synthesis, throughput

from helpers import QUICK, small_forest

STAT_TEXT = """
3. Printing statistics.

=== tiny ===

        +----------Local Count, excluding submodules.
        | 
       53 wires
      336 wire bits
       16 public wires
      182 public wire bits
       10 ports
      119 port bits
       40 cells
        1   BUFG
        2   CARRY4
        1   DSP48E1
       16   FDRE
       11   LUT2
        5   LUT3
        3   RAM64M
        1   RAMB18E1

"""

#: The layout of Yosys before 0.4x (``Number of cells:``, type then count).
STAT_TEXT_OLD = """
=== tiny ===

   Number of wires:                 53
   Number of wire bits:            336
   Number of cells:                 40
     BUFG                            1
     CARRY4                          2
     DSP48E1                         1
     FDRE                           16
     LUT2                           11
     LUT3                            5
     RAM64M                          3
     RAMB18E1                        1

"""

STAT_JSON = """{
   "creator": "Yosys 0.70",
   "invocation": "stat -json ",
   "modules": {
      "\\\\tiny": {
         "num_cells":         40,
         "num_cells_by_type": {"BUFG": 1, "CARRY4": 2, "DSP48E1": 1, "FDRE": 16,
                               "LUT2": 11, "LUT3": 5, "RAM64M": 3, "RAMB18E1": 1}
      }
   }
}"""

TINY_CELLS = {"BUFG": 1, "CARRY4": 2, "DSP48E1": 1, "FDRE": 16, "LUT2": 11, "LUT3": 5,
              "RAM64M": 3, "RAMB18E1": 1}

LTP_TEXT = """
4. Executing LTP pass (find longest path).

Longest topological path in tiny (length=1):
    0: \\q [7]
    1: $abc$22712$aiger$o438 (via $abc$22712$lut$aiger$o438)
"""


class Tiny(wiring.Component):
    def __init__(self):
        super().__init__({"a": In(signed(18)), "b": In(signed(18)), "p": Out(signed(36)),
                          "addr": In(10), "d": Out(18), "we": In(1), "s": Out(8),
                          "q": Out(8)})

    def elaborate(self, platform):
        m = Module()
        m.submodules.big = big = Memory(shape=18, depth=1024, init=[])
        m.submodules.small = small = Memory(shape=8, depth=64, init=range(64))
        rb, wb = big.read_port(), big.write_port()
        rs, ws = small.read_port(domain="comb"), small.write_port()
        ra, rb_ = Signal(signed(18)), Signal(signed(18))
        acc = Signal(8)
        m.d.sync += [ra.eq(self.a), rb_.eq(self.b), self.p.eq(ra * rb_),
                     acc.eq(acc + self.a[:8]), self.s.eq(acc ^ (acc >> 3) ^ rs.data)]
        m.d.comb += [rb.addr.eq(self.addr), self.d.eq(rb.data), wb.addr.eq(self.addr),
                     wb.data.eq(self.b), wb.en.eq(self.we), rs.addr.eq(self.addr[:6]),
                     ws.addr.eq(self.addr[4:]), ws.data.eq(self.a[:8]), ws.en.eq(self.we),
                     self.q.eq(rs.data)]
        return m


@pytest.mark.parametrize("text", [STAT_TEXT, STAT_TEXT_OLD, STAT_JSON],
                         ids=["text", "old-text", "json"])
def test_parse_stat(text):
    assert synthesis.parse_stat(text) == TINY_CELLS


def test_parse_stat_last_module_counts():
    two = STAT_TEXT.replace("=== tiny ===", "=== other ===") + STAT_TEXT
    assert synthesis.parse_stat(two) == TINY_CELLS


def test_parse_ltp():
    assert synthesis.parse_ltp(LTP_TEXT) == 1
    assert synthesis.parse_ltp("4. Executing LTP pass (find longest path).\n") is None
    assert synthesis.parse_ltp(LTP_TEXT + LTP_TEXT.replace("length=1", "length=7")) == 7


def test_resources_of_tiny():
    r = synthesis.resources(TINY_CELLS)
    assert r["LUT_logic"] == 16 and r["LUT_memory"] == 12 and r["LUT"] == 28
    assert r["LUTRAM_cells"] == 3 and r["FF"] == 16 and r["DSP48E1"] == 1
    assert r["RAMB36"] == 0.5 and r["unknown"] == {}


def test_resources_and_percentages():
    cells = {"LUT6": 1000, "LUT1": 93, "INV": 7, "RAM32M": 10, "RAM64X1D": 5,
             "SRLC32E": 3, "FDRE": 400, "FDSE": 37, "DSP48E1": 90, "RAMB36E1": 100,
             "RAMB18E1": 9, "MUXF7": 4, "XORCY": 2}
    r = synthesis.resources(cells)
    assert r["LUT_logic"] == 1100
    assert r["LUT_memory"] == 10 * 4 + 5 * 2 + 3
    assert r["LUT"] == 1153 and r["FF"] == 437
    assert r["RAMB36"] == 104.5 and r["unknown"] == {"XORCY": 2}
    z = synthesis.utilisation(r, "XC7Z045")
    assert z["LUT"] == pytest.approx(100 * 1153 / 218_600)
    assert z["FF"] == pytest.approx(100 * 437 / 437_200)
    assert z["DSP48E1"] == pytest.approx(10.0)
    assert z["RAMB36"] == pytest.approx(100 * 104.5 / 545)
    k = synthesis.utilisation(r, "XC7K325T")
    assert k["DSP48E1"] == pytest.approx(100 * 90 / 840)
    assert k["RAMB36"] == pytest.approx(100 * 104.5 / 445)
    s = synthesis.add_resources([r, r])
    assert s["LUT"] == 2306 and s["RAMB36"] == 209 and s["unknown"] == {"XORCY": 4}


def test_synthesize_tiny(tmp_path):
    from amaranth.back import rtlil
    text = rtlil.convert(Tiny(), name="tiny", emit_src=False)
    res = synthesis.synthesize(text, top="tiny", name="tiny", cache=tmp_path)
    assert res["cells"] == TINY_CELLS and not res["cached"]
    assert res["resources"]["RAMB18E1"] == 1 and res["lut_depth"] >= 1
    again = synthesis.synthesize(text, top="tiny", name="tiny", cache=tmp_path)
    assert again["cached"] and again["cells"] == res["cells"]


def small_netlist(build=QUICK):
    cfg, forest = small_forest()
    from amaranth.back import rtlil
    from tauflow.rtl.core import Core
    core = Core.from_forest(forest, cfg=cfg, width=40, height=32, build=build)
    return rtlil.convert(core, name=netlist.TOP, emit_src=False)


@pytest.mark.parametrize("store", ["onchip", "ddr"])
def test_stage_sources_cover_the_core(store):
    text = small_netlist(QUICK.replace(frame_store=store))
    mods = netlist.split_modules(text)
    parts = netlist.stage_sources(text)
    assert {"tauflow_core.pipeline.spatial", "tauflow_core.pipeline.forest",
            "tauflow_core.regs", "glue"} <= set(parts)
    assert ("tauflow_core.pipeline.history" in parts) == (store == "ddr")
    # every module lands in exactly one part (the top and pipeline in the glue)
    for name in mods:
        holders = [p for p, t in parts.items() if f"module \\{name}\n" in t
                   or f"module {name}\n" in t]
        stubbed = [p for p in holders if p == "glue" and name not in (netlist.TOP, f"{netlist.TOP}.pipeline")]
        assert len(holders) - len(stubbed) == 1, name
    glue = parts["glue"]
    assert glue.count("attribute \\blackbox 1") == len(parts) - 1
    # the stubs keep every port of the part
    spatial = netlist.split_modules(glue)["tauflow_core.pipeline.spatial"]
    full = mods["tauflow_core.pipeline.spatial"]
    ports = [ln for ln in full.splitlines() if " input " in ln or " output " in ln]
    assert ports and all(p in spatial for p in ports if p.lstrip().startswith("wire"))


def test_truncated_forest():
    cfg, forest = small_forest()
    f2 = accuracy.truncated_forest(forest, 2)
    assert f2.n_trees == 2 and f2.config.n_trees == 2
    assert fixed.average_terms(f2.config) != fixed.average_terms(cfg)
    from tauflow.model.fixed import FixedModel
    q, q2 = FixedModel(cfg, forest).qforest, FixedModel(f2.config, f2).qforest
    x = np.random.default_rng(0).integers(-2000, 2000, (50, cfg.n_inputs))
    leaves, _ = q.traverse(x)
    leaves2, _ = q2.traverse(x)
    assert np.array_equal(leaves[:2], leaves2)
    with pytest.raises(ValueError):
        accuracy.truncated_forest(forest, forest.n_trees + 1)


def test_frame_rates_arithmetic():
    from tauflow.model.config import DEFAULT
    from tauflow.rtl.pipeline import BUILDS
    b = BUILDS["default"].replace(frame_store="onchip")
    st = throughput.stage_cycles(DEFAULT, b, 320, 240)
    c = max(st.values())
    cpf = round(c * 320 * (240 + 22.0))
    sim = {"width": 320, "height": 240, "cycles_per_frame": [cpf, cpf]}
    fr = throughput.frame_rates(DEFAULT, b, sim, fast=BUILDS["fast"])
    assert fr["fill_rows"] == pytest.approx(22.0, abs=1e-3)
    r320, r640, r720 = fr["rows"]
    assert r320["fps"] == pytest.approx(b.clock_mhz * 1e6 / cpf)
    assert r640["core_frame"] == "320x240" and r640["fps"] == pytest.approx(r320["fps"])
    assert r720["core_frame"] == "320x180"
    assert r720["cycles_per_frame"] == round(max(c * 320 * (180 + 22.0), 1280 * 720))
    f = r640["fast"]
    assert f["cycles_per_frame"] == round(throughput.frame_cycles(DEFAULT, BUILDS["fast"], 640, 480, 22.0))


@pytest.mark.slow
def test_report_files_small(tmp_path):
    """The whole report on the small configuration's 40 x 32 core: one flattened
    synthesis, a short simulation; the files and their structure."""
    cfg, forest = small_forest()
    rep = report.report(out=tmp_path, width=40, height=32, route="full", stores=("onchip",),
                   sim=True, sim_frames_n=3, cfg=cfg, forest=forest, build=QUICK,
                   log=lambda *a: None)
    md = (tmp_path / "report.md").read_text()
    js = json.loads((tmp_path / "report.json").read_text())
    assert (tmp_path / "forest" / "forest.json").exists()
    assert js["synthesis"]["route"] == "full"
    row = js["resources"][0]
    assert row["frame_store"] == "onchip" and row["resources"]["LUT"] > 0
    assert row["resources"]["FF"] > 0 and row["lut_depth"] > 0
    sim = js["simulation"]
    assert len(sim["cycles_per_frame"]) == 2 and sim["latency_cycles"] > 0
    assert sim["cycles_per_pixel"] >= max(throughput.stage_cycles(cfg, QUICK, 40, 32).values())
    assert [r["camera"] for r in js["frame_rates"]["rows"]] == ["320x240", "640x480", "1280x720"]
    mem = js["memory"]
    assert mem["forest_used_bytes"] <= mem["forest_allocated_bytes"]
    assert mem["ddr_bandwidth_bytes_s"] == pytest.approx(
        sum(mem["ddr_bytes_per_pixel"].values()) * 40 * 32 * cfg.fps)
    for heading in ("## Resources", "## Logic depth", "## Throughput", "## Memory",
                    "XC7Z045", "XC7K325T", "estimate"):
        assert heading in md
    assert (tmp_path / "full.json").exists()
    assert rep["resources"][0]["resources"] == row["resources"]


# make regress: the whole small core synthesised flat, its timing summary and 3 frames
# simulated take about 4 minutes alone (make test's budget); each path is in make test
# on its own (test_synthesize_tiny, tests/test_timing.py, the core testbench tests).
@pytest.mark.slow
def test_build_entry_small(tmp_path):
    """A build's entry of the builds table (small configuration, 40 x 32, simulated):
    the fields scripts read, and their arithmetic."""
    from tauflow.rtl.pipeline import Target
    cfg, forest = small_forest()
    b = QUICK.replace(name="quick-entry", frame_store="ddr", target=Target(40, 32, 30.0))
    e = report.build_entry(cfg, forest, b, out=tmp_path, route="full", frames=3,
                           log=lambda *a: None)
    for k in ("name", "width", "height", "stride", "clock_mhz", "cycles_per_pixel", "fps",
              "simulated", "lut", "ff", "dsp", "ramb36", "xc7z045_percent"):
        assert k in e, k
    assert e["simulated"] and e["frames_simulated"] == 3 and (e["width"], e["height"]) == (40, 32)
    cpf = sum(e["cycles_per_frame"]) / len(e["cycles_per_frame"])
    assert e["cycles_per_pixel"] == pytest.approx(cpf / (40 * 32))
    assert e["cycles_per_pixel"] >= e["schedule_cycles_per_pixel"]
    assert e["fps"] == pytest.approx(b.clock_mhz * 1e6 / cpf)
    z = synthesis.utilisation({"LUT": e["lut"], "LUT_memory": 0, "FF": e["ff"],
                               "DSP48E1": e["dsp"], "RAMB36": e["ramb36"]}, "XC7Z045")
    assert e["xc7z045_percent"]["lut"] == pytest.approx(z["LUT"]) and e["lut"] > 0
    assert e["xc7z045_percent"]["ramb36"] == pytest.approx(z["RAMB36"])
    assert e["ddr_bytes_s"] > 0 and e["meets_target"] == (e["fps"] >= 30.0)
    md = "\n".join(render.builds_markdown([e]))
    assert "| quick-entry | 40x32 |" in md and "simulated, 3 frames" in md


def test_sweep_outputs(tmp_path):
    res = {"generated": "now", "width": 320, "height": 240, "frame_store": "ddr",
           "fill_rows": 22.3, "images": "all 12", "rows": []}
    base = synthesis.resources({"LUT6": 100, "FDRE": 50, "DSP48E1": 4, "RAMB36E1": 2})
    from dataclasses import asdict

    from tauflow.rtl.pipeline import BUILDS
    for label, k, fps, mae in (("a", 20, 30.0, 0.29), ("b", 10, 30.0, 0.31)):
        res["rows"].append({"label": label, "trees": k, "build": asdict(BUILDS["default"]),
                            "resources": base, "lut_depth": 5, "cycles_per_pixel": 63.0,
                            "fps": fps, "mae": mae})
    md = render.sweep_markdown(res)
    assert md.count("\n| a |") == 1 and "0.3100" in md
    render.sweep_plots(res, tmp_path)
    assert (tmp_path / "sweep_accuracy.png").stat().st_size > 1000


@pytest.mark.parametrize("module", ["tauflow.tools.report", "tauflow.tools.emit",
                                    "tauflow.tools.stages"])
def test_tools_run_as_commands(module):
    """The Makefile's ``python -m`` entry points answer (``--help``: usage, exit 0)."""
    import subprocess
    import sys
    p = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith(f"usage: python -m {module}")


def test_unknown_build_is_one_line_error(capsys):
    """A build name not in BUILDS: one line on stderr, exit 2, nothing written."""
    assert report.main(["builds", "--builds", "fast,nosuch", "--no-sim",
                        "--out", "/nonexistent/never"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no build named nosuch" in err


def test_ecp5_only_without_parts_is_one_line_error(capsys, tmp_path):
    """``builds --ecp5-only`` routes only the parts named: without any, one line on
    stderr, exit 2, nothing written."""
    assert report.main(["builds", "--builds", "hd", "--ecp5-only",
                        "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--ecp5-only needs --ecp5-parts" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("args,msg", [
    (["--mem-latency", "50,x"], "--mem-latency wants comma-separated integers"),
    (["--mem-latency", "-5"], "--mem-latency wants integers >= 0"),
    (["--sim-size", "128"], "--sim-size wants WxH"),
])
def test_throughput_bad_option_is_one_line_error(capsys, args, msg):
    """A malformed throughput option: one line on stderr, exit 2, before anything is
    built or written."""
    assert report.main(["throughput", "--builds", "fast", *args,
                        "--out", "/nonexistent/never"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and msg in err


def _memories_rtlil(ram_init, rom_init):
    from amaranth.back import rtlil

    class Two(wiring.Component):
        def __init__(self):
            super().__init__({"a": In(3), "d": In(8), "we": In(1), "q": Out(16)})

        def elaborate(self, platform):
            m = Module()
            m.submodules.ram = ram = Memory(shape=8, depth=8, init=ram_init)
            m.submodules.rom = rom = Memory(shape=8, depth=8, init=rom_init)
            w, r1, r2 = ram.write_port(), ram.read_port(), rom.read_port()
            m.d.comb += [w.addr.eq(self.a), w.data.eq(self.d), w.en.eq(self.we),
                         r1.addr.eq(self.a), r2.addr.eq(self.a),
                         self.q.eq(r1.data | (r2.data << 8))]
            return m

    return rtlil.convert(Two(), name="two", emit_src=False)


def test_parts_differing_only_in_written_contents_share_a_key():
    """The tree engines' rule: only a written memory's initial contents are blanked."""
    base = _memories_rtlil(list(range(8)), [3] * 8)
    other_ram = _memories_rtlil([7] * 8, [3] * 8)
    other_rom = _memories_rtlil(list(range(8)), [5] * 8)
    assert base != other_ram and base != other_rom
    key = synthesis.without_written_contents
    assert key(base) == key(other_ram)
    assert key(base) != key(other_rom)
    assert key(base) != base                    # something was blanked


@pytest.mark.parametrize("jobs", [1, 2, 3])
def test_synthesize_core_jobs(monkeypatch, jobs):
    """``jobs`` Yosys runs at a time: the same parts in the same order whatever ``jobs``,
    parts differing only in written memory contents synthesised once, never more than
    ``jobs`` runs at once, and (with more than one) runs overlapping."""
    import threading
    import time
    p = netlist.TOP + ".pipeline."
    ram = _memories_rtlil(list(range(8)), [3] * 8)
    sources = {p + "dog": "module dog", p + "forest.tree0": ram,
               p + "forest.tree1": _memories_rtlil([7] * 8, [3] * 8),
               p + "features": "module features", "glue": "module glue"}
    monkeypatch.setattr(synthesis, "stage_sources", lambda text: dict(sources))
    lock, now, peak, calls = threading.Lock(), [0], [0], []

    def fake(src, *, top, name, cache, timeout=None, script=None):
        with lock:
            now[0] += 1
            peak[0] = max(peak[0], now[0])
            calls.append(name)
        time.sleep(0.2)
        with lock:
            now[0] -= 1
        n = len(src)
        return {"resources": {"LUT": n, "LUT_memory": 0, "FF": 1, "DSP48E1": 0,
                              "RAMB36": 0.5, "unknown": {}},
                "lut_depth": n % 7, "seconds": 1.0, "cached": False, "hash": name}

    monkeypatch.setattr(synthesis, "synthesize", fake)
    r = synthesis.synthesize_core("", name="t", cache=None, jobs=jobs, log=lambda s: None)
    assert list(r["parts"]) == ["dog", "forest.tree0", "forest.tree1", "features", "glue"]
    assert sorted(calls) == sorted(f"t-{k}" for k in ["dog", "forest.tree0", "features",
                                                      "glue"])
    assert r["parts"]["forest.tree1"]["same_as"] == "forest.tree0"
    assert r["resources"]["RAMB36"] == 2.5 and r["seconds"] == 5.0
    assert peak[0] == min(jobs, 4)
    with pytest.raises(ValueError, match="jobs must be at least 1"):
        synthesis.synthesize_core("", name="t", cache=None, jobs=0)
