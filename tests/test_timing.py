"""Timing evidence (tools/timing.py): logic levels per endpoint, DSP48E1 and block RAM
registers, from Yosys JSON netlists: a hand-made netlist whose levels are counted by
hand, small Amaranth designs through :func:`~tauflow.tools.synthesis.synthesize` (about
12 s of Yosys each), a combinational loop, and the nextpnr log parser."""

import json

import pytest
from amaranth import Module, Signal, signed
from amaranth.back import rtlil
from amaranth.lib import memory, wiring
from amaranth.lib.wiring import In, Out

from tauflow.tools import ecp5, synthesis, timing


def _cell(type_, conns, outs=("O",), params=None):
    return {"hide_name": 1, "type": type_, "parameters": params or {}, "attributes": {},
            "port_directions": {p: ("output" if p in outs else "input") for p in conns},
            "connections": {p: list(b) for p, b in conns.items()}}


def _netlist(cells, ports):
    return {"creator": "Yosys (hand-made)",
            "modules": {"hand": {"attributes": {"top": "1"}, "ports": ports, "cells": cells,
                                 "netnames": {"x": {"hide_name": 0, "bits": [2],
                                                    "attributes": {}}}}}}


def hand_made():
    """Port ``a`` (bit 2) -> FF r0 (Q 3) -> LUT6 l1 (O 4) -> LUT6 l2 (O 5) -> MUXF7
    m (O 6) -> CARRY4 c1 (S0; CO3 7) -> CARRY4 c2 (CI; O0 8) -> FF r1; l1 -> FF r2;
    r0 -> FF r3; c1's O0 (9) -> RAMB18E1 b (address; DOADO 10, no DOA_REG; DOBDO 11,
    DOB_REG) whose DOADO feeds FF r4 and DOBDO a LUT2 l3 (O 12) -> FF r5; a DSP48E1
    whose A comes from r0 (a flip-flop), B from the port: A1 B0 M1 P1."""
    ff = lambda d: _cell("FDRE", {"C": [1], "CE": ["1"], "R": ["0"], "D": [d], "Q": [d + 100]},
                         outs=("Q",))
    cells = {
        "r0": _cell("FDRE", {"C": [1], "CE": ["1"], "R": ["0"], "D": [2], "Q": [3]},
                    outs=("Q",)),
        "l1": _cell("LUT6", {"I0": [3], "I1": ["0"], "O": [4]}, params={"INIT": "10"}),
        "l2": _cell("LUT6", {"I0": [4], "O": [5]}),
        "m": _cell("MUXF7", {"I0": [5], "I1": ["0"], "S": [3], "O": [6]}),
        "c1": _cell("CARRY4", {"S": [6, "0", "0", "0"], "DI": ["0"] * 4, "CI": ["0"],
                               "CYINIT": ["0"], "O": [9, 20, 21, 22], "CO": [23, 24, 25, 7]},
                    outs=("O", "CO")),
        "c2": _cell("CARRY4", {"S": ["0"] * 4, "DI": ["0"] * 4, "CI": [7], "CYINIT": ["0"],
                               "O": [8, 26, 27, 28], "CO": [29, 30, 31, 32]},
                    outs=("O", "CO")),
        "r1": ff(8), "r2": ff(4), "r3": ff(3), "r4": ff(10), "r5": ff(12),
        "b": _cell("RAMB18E1", {"CLKARDCLK": [1], "ADDRARDADDR": [9], "DOADO": [10],
                                "DOBDO": [11], "DOPADOP": [], "DOPBDOP": []},
                   outs=("DOADO", "DOBDO", "DOPADOP", "DOPBDOP"),
                   params={"DOA_REG": "00000000000000000000000000000000",
                           "DOB_REG": "00000000000000000000000000000001"}),
        "l3": _cell("LUT2", {"I0": [11], "I1": [10], "O": [12]}),
        "dsp": _cell("DSP48E1", {"CLK": [1], "A": [3, "0"], "B": [2], "P": [40, 41]},
                     outs=("P",),
                     params={"AREG": "00000000000000000000000000000001", "BREG": "0",
                             "MREG": "1", "PREG": "1", "USE_MULT": "MULTIPLY",
                             "USE_DPORT": "FALSE"}),
    }
    ports = {"clk": {"direction": "input", "bits": [1]}, "a": {"direction": "input", "bits": [2]},
             "y": {"direction": "output", "bits": [5]}}
    return _netlist(cells, ports)


def test_levels_by_hand(tmp_path):
    # r0 0 (from a port), r3 0, r2 1 (l1), r1 5 (l1 l2 m c1 c2), b 4 (l1 l2 m c1),
    # r4 0 (DOADO straight in), r5 1 (l3), dsp 0 (A from r0, B from the port)
    p = tmp_path / "hand.json"
    p.write_text(json.dumps(hand_made(), indent=2))
    res = timing.analyse_file(p)
    lv = res["levels"]
    assert lv["histogram"] == {"0": 4, "1": 2, "4": 1, "5": 1}
    assert lv["max"] == 5 and lv["endpoints"] == 8
    assert lv["lut_max"] == 3               # l1 l2 m; the two CARRY4 count zero
    assert lv["ports_max"] == 2             # y is l2's output
    d = res["dsp"]
    assert d["count"] == 1 and d["areg"] == 1 and d["breg"] == 0
    assert d["mreg"] == d["preg"] == 1 and d["configs"] == {"A1 B0 M1 P1": 1}
    assert d["inputs_registered"] == 0 and d["fully_pipelined"] == 0   # B from a port
    assert res["bram"] == {"count": 1, "ports_used": 2, "do_reg": 1, "fabric_reg": 0,
                           "unregistered": 1}
    # DOADO feeds only r4 once l3 reads DOBDO alone: then it counts as registered in fabric
    n = hand_made()
    n["modules"]["hand"]["cells"]["l3"]["connections"]["I1"] = ["0"]
    assert timing.analyse(timing._from_dict(n))["bram"]["fabric_reg"] == 1
    # the dict route reads the same netlist as the streamed file
    assert timing.analyse(timing._from_dict(hand_made())) == res


def test_combinational_loop_raises():
    n = hand_made()
    n["modules"]["hand"]["cells"]["l1"]["connections"]["I1"] = [6]     # m feeds l1 back
    with pytest.raises(ValueError, match="combinational loop"):
        timing.analyse(timing._from_dict(n))


def test_no_top_module_raises(tmp_path):
    n = hand_made()
    n["modules"]["other"] = n["modules"]["hand"] | {"attributes": {}}
    del n["modules"]["hand"]["attributes"]["top"]
    with pytest.raises(ValueError, match="no top module"):
        list(timing._from_dict(n))


class Adder(wiring.Component):
    """Registered 16-bit add: ``o`` = ``a`` + ``b`` (17 bits), one cycle."""
    a: In(16)
    b: In(16)
    o: Out(17)

    def elaborate(self, platform):
        m = Module()
        ra, rb = Signal(16), Signal(16)
        m.d.sync += [ra.eq(self.a), rb.eq(self.b), self.o.eq(ra + rb)]
        return m


def test_levels_of_a_synthesised_adder(tmp_path):
    """Yosys maps the add to one LUT2 per bit and five CARRY4: bit 0 is the LUT alone
    (1 level), bits 1-3 leave the first CARRY4 (2), then 4-7 (3), 8-11 (4), 12-15 (5),
    the carry out the fifth CARRY4 (6); the 32 input flip-flops are 0."""
    text = rtlil.convert(Adder(), name="adder", emit_src=False)
    res = synthesis.synthesize(text, top="adder", name="adder", cache=tmp_path)
    assert res["cells"]["CARRY4"] == 5
    lv = res["timing"]["levels"]
    assert lv["histogram"] == {"0": 32, "1": 1, "2": 3, "3": 4, "4": 4, "5": 4, "6": 1}
    assert lv["lut_max"] == res["lut_depth"] == 1       # Yosys's ltp agrees
    assert not list(tmp_path.glob("*/netlist.json"))    # the cache keeps the summary only
    assert synthesis.synthesize(text, top="adder", name="adder", cache=tmp_path
                                )["timing"] == res["timing"]


class DspRam(wiring.Component):
    """``p``: a multiply with every register (inputs, product, output: 3 cycles);
    ``q``: the same multiply straight from the ports, registered once; ``d``: a block
    RAM read (1 cycle) plus one, registered; ``e``: another block RAM's read data
    registered as is."""
    a: In(signed(16))
    b: In(signed(16))
    p: Out(signed(32))
    q: Out(signed(32))
    addr: In(10)
    d: Out(17)
    e: Out(16)

    def elaborate(self, platform):
        m = Module()
        ra, rb, pr = Signal(signed(16)), Signal(signed(16)), Signal(signed(32))
        m.d.sync += [ra.eq(self.a), rb.eq(self.b), pr.eq(ra * rb), self.p.eq(pr)]
        m.d.sync += self.q.eq(self.a * self.b)
        m.submodules.mem = mem = memory.Memory(shape=16, depth=1024, init=range(1024))
        m.submodules.mem2 = mem2 = memory.Memory(shape=16, depth=1024, init=range(1024))
        rd, rd2 = mem.read_port(), mem2.read_port()
        ra2 = Signal(10)
        m.d.sync += ra2.eq(self.addr)
        m.d.comb += [rd.addr.eq(ra2), rd2.addr.eq(ra2)]
        m.d.sync += [self.d.eq(rd.data + 1), self.e.eq(rd2.data)]
        return m


def test_dsp_and_bram_registers(tmp_path):
    """xilinx_dsp packs the registered multiply's input registers into AREG / BREG, the
    product's into MREG and the output into PREG: fully pipelined.  The other multiply's
    one register becomes MREG, its inputs come from ports: not fully pipelined.  Neither
    block RAM uses DOA_REG: one output goes into an adder, the other into flip-flops."""
    text = rtlil.convert(DspRam(), name="dspram", emit_src=False)
    res = synthesis.synthesize(text, top="dspram", name="dspram", cache=tmp_path)
    d = res["timing"]["dsp"]
    assert res["cells"]["DSP48E1"] == d["count"] == 2
    assert d["configs"] == {"A1 B1 M1 P1": 1, "A0 B0 M1 P0": 1}
    assert d["fully_pipelined"] == 1 and d["inputs_registered"] == 1
    assert d["mreg"] == 2 and d["preg"] == 1
    assert res["timing"]["bram"] == {"count": 2, "ports_used": 2, "do_reg": 0,
                                     "fabric_reg": 1, "unregistered": 1}


@pytest.mark.parametrize("kind,axis,share,width", [
    ("gabor", "y", False, 16), ("gauss", "y", False, 16), ("gauss", "y", True, 16),
    pytest.param("gabor", "y", False, 128, id="gabor-y-banked")])
def test_folded_filter_registers(tmp_path, kind, axis, share, width):
    """The spatial stage's folded filters (small configuration), synthesised: every
    filter multiplier and every Gabor energy squarer (one per combiner lane) is fully
    pipelined (operands, M and P registers; the shared Gauss's operands registered after
    their multiplexer); every block RAM read is
    registered before any logic, also where the line memory is several block RAMs deep
    (``width`` 128: 1,152 words of 36 bits, which Yosys alone would cascade through
    multiplexers; rtl/bram.py banks them)."""
    from tauflow.model.config import small_config
    from tauflow.rtl.folded import FoldedFilter, combine_plan
    from tauflow.rtl.layouts import shape_of
    cfg = small_config()
    code = shape_of(cfg.fx.spatial_mid if kind == "gabor" else cfg.fx.temporal)
    f = FoldedFilter(cfg=cfg, axis=axis, kind=kind, code=code, width=width, height=8,
                     share=share)
    res = synthesis.synthesize(rtlil.convert(f, name="top", emit_src=False), top="top",
                               name=f"folded-{kind}-{width}", cache=tmp_path,
                               script=synthesis.SCRIPT_NARROW_MUX)
    d, b = res["timing"]["dsp"], res["timing"]["bram"]
    squarers = combine_plan(cfg, f.period)[0] if kind == "gabor" else 0
    assert d["count"] > squarers
    assert d["preg"] == d["mreg"] == d["count"]
    assert d["fully_pipelined"] == d["count"]
    assert b["count"] >= (2 if width == 128 else 1)
    assert b["unregistered"] == 0 and b["do_reg"] + b["fabric_reg"] == b["ports_used"]


@pytest.mark.parametrize("width", [1280, 640])
def test_line_window_registers(tmp_path, width):
    """The DoG's line window of the default configuration (40 lines of 8-bit pixels),
    synthesised: at 1280 wide (the hd build; banked, rtl/line_window.py) as at 640 (one
    memory) every block RAM read is registered before any logic.  Fails on the single
    memory at 1280 (Yosys cascades it three blocks deep: 54 ports into LUTs)."""
    from tauflow.model.config import DEFAULT
    from tauflow.rtl.layouts import shape_of
    from tauflow.rtl.line_window import LineWindow
    f = LineWindow(size=DEFAULT.dog_size, elem=shape_of(DEFAULT.fx.pixel), width=width,
                   height=8)
    res = synthesis.synthesize(rtlil.convert(f, name="top", emit_src=False), top="top",
                               name=f"line-window-{width}", cache=tmp_path)
    b = res["timing"]["bram"]
    assert b["count"] >= 9
    assert b["unregistered"] == 0 and b["do_reg"] + b["fabric_reg"] == b["ports_used"]


@pytest.mark.parametrize("registered", [True, False])
def test_queue_registers(tmp_path, registered):
    """A row queue of the hd build's grid stage (1,296 words of 13 bits), synthesised:
    as a RegisteredQueue (rtl/streams.py) every block RAM read is registered before any
    logic; as SyncFIFOBuffered none is (its memory's read data is the queue's output)."""
    from tauflow.rtl.streams import queue
    q = queue(13, 1296, registered=registered)
    ports = [q.w_data, q.w_en, q.w_rdy, q.r_data, q.r_en, q.r_rdy, q.level]
    res = synthesis.synthesize(rtlil.convert(q, name="top", emit_src=False, ports=ports),
                               top="top", name=f"queue-{registered}", cache=tmp_path)
    b = res["timing"]["bram"]
    assert b["count"] >= 1
    if registered:
        assert b["unregistered"] == 0 and b["do_reg"] + b["fabric_reg"] == b["ports_used"]
    else:
        assert b["unregistered"] == b["ports_used"]


@pytest.mark.parametrize("walkers", [1, 2])
def test_tree_engine_registers(tmp_path, walkers):
    """A tree engine of the default configuration (two banks of 1,024 node words, one
    block RAM a copy), synthesised: every read port's data is registered before the
    compare (the block RAM's output register), on the read-only port and on the port
    the writes share."""
    from tauflow.model.config import DEFAULT
    from tauflow.model.forest import load_default
    from tauflow.model.nodemem import QuantForest
    from tauflow.rtl.tree_engine import TreeEngine
    words = QuantForest.from_forest(load_default(DEFAULT), DEFAULT).words()[0]
    e = TreeEngine(DEFAULT, words=words, walkers=walkers, banks=2)
    res = synthesis.synthesize(rtlil.convert(e, name="top", emit_src=False), top="top",
                               name=f"tree-engine-{walkers}", cache=tmp_path)
    b = res["timing"]["bram"]
    assert b["count"] >= 1 and b["ports_used"] == walkers * b["count"]
    assert b["unregistered"] == 0 and b["do_reg"] + b["fabric_reg"] == b["ports_used"]


def test_merge():
    a = {"levels": {"histogram": {"0": 2, "3": 1}, "max": 3, "lut_max": 3, "ports_max": 1},
         "dsp": {"count": 1, "mreg": 1, "configs": {"A1 B1 M1 P1": 1}},
         "bram": {"count": 2, "do_reg": 1}}
    b = {"levels": {"histogram": {"3": 4, "7": 1}, "max": 7, "lut_max": 5, "ports_max": 0},
         "dsp": {"count": 2, "mreg": 0, "configs": {"A1 B1 M1 P1": 1, "A0 B0 M0 P1": 1}},
         "bram": {"count": 1, "do_reg": 0}}
    m = timing.merge([a, b, None])
    assert m["levels"]["histogram"] == {"0": 2, "3": 5, "7": 1}
    assert (m["levels"]["max"], m["levels"]["lut_max"], m["levels"]["endpoints"]) == (7, 5, 8)
    assert m["dsp"]["count"] == 3 and m["dsp"]["configs"]["A1 B1 M1 P1"] == 2
    assert m["bram"] == {"count": 3, "do_reg": 1}


NEXTPNR_LOG = """\
Info: Max frequency for clock 'clk': 158.10 MHz (PASS at 150.00 MHz)
Info: Routing complete.
Info: Critical path report for clock 'clk' (posedge -> posedge):
Info: Max frequency for clock 'clk': 193.54 MHz (PASS at 150.00 MHz)
"""


def test_parse_nextpnr_fmax():
    assert ecp5.parse_nextpnr_fmax(NEXTPNR_LOG) == {"clk": 193.54}   # after routing
    assert ecp5.parse_nextpnr_fmax("Info: Routing complete.\n") == {}


def test_timing_table_and_ecp5_text(tmp_path):
    """The report's timing table: a row per part, the levels in their bins, the DSP and
    block RAM counts; a part without a summary shows dashes; the ECP5 table says it is
    not Vivado timing."""
    from tauflow.tools import render
    p = tmp_path / "hand.json"
    p.write_text(json.dumps(hand_made(), indent=2))
    t = timing.analyse_file(p)
    L = render.timing_markdown("build x", {"hand": {"timing": t}, "old": {}}, timing.merge([t]))
    assert L[0].startswith("**Timing evidence, build x**")
    row = next(ln for ln in L if ln.startswith("| hand "))
    # 8 endpoints: 0-2 holds 6, 3-4 one (the RAM's address), 5-6 one; max 5, LUT only 3
    assert row.startswith("| hand | 8 | 6 | 1 | 1 |  |  |  | **5** | 3 | 2 | 1: A 1 B 0 M 1 P 1;")
    assert row.endswith("| 2: 1 / 0 / **1** |")
    assert next(ln for ln in L if ln.startswith("| old ")).count("| - ") == 12
    assert any(ln.startswith("| **all parts** | 8 |") for ln in L)
    assert render.timing_markdown("y", {"old": {}}, None) == []
    e = render.ecp5_markdown({"text": "t", "rows": [{"part": "dog", "device": "d",
                                                      "target_mhz": 150, "fmax_mhz": {"clk": 201.5},
                                                      "cells": {"LUT4": 10}, "seconds": 3}]})
    assert "not Xilinx/Vivado timing" in e[0] and "| dog | d | 150 MHz | **clk 201.5 MHz** |" in e[6]
