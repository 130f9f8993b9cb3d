"""The simulation infrastructure (sim/) on a two-register stream pipeline."""

import re

import numpy as np
import pytest

from tauflow.sim import runner
from tauflow.sim.loopback import LAYOUT, Loopback
from tauflow.sim.payload import Codec
from tauflow.sim.streams import STALLS


def test_codec_roundtrip():
    c = Codec(LAYOUT)
    beat = {"a": -3, "b": [1, 31, 0], "last": 1}
    assert c.unpack(c.pack(beat)) == beat
    with pytest.raises(ValueError):
        c.pack({"a": 256, "b": [0, 0, 0], "last": 0})


@pytest.mark.parametrize("stall_in", STALLS)
@pytest.mark.parametrize("stall_out", STALLS)
def test_loopback(stall_in, stall_out):
    rng = np.random.default_rng(5)
    n = 300
    data = {"a": rng.integers(-256, 256, n), "b": rng.integers(0, 32, (n, 3)),
            "stall_in": stall_in, "stall_out": stall_out, "seed": 3}
    runner.run(Loopback(), name="loopback", test_module="test_loopback", data=data)


def test_build_publishes_only_the_ports():
    """A cocotb build makes exactly the top module's ports VPI-visible (cocotb's
    ``--public-flat-rw`` turned off, ``ports.vlt``): the symbol table Verilator writes
    names those and no internal signal (the old build named 51 entries here)."""
    text = runner.verilog(Loopback())
    ports = runner.top_ports(text)
    assert {"clk", "rst", "i__valid", "o__payload"} <= set(ports)
    bdir = runner.build(Loopback(), name="loopback")
    inserted = set()
    for cpp in bdir.glob("Vtop*.cpp"):
        inserted |= set(re.findall(r'varInsert\("([^"]+)"', cpp.read_text()))
    assert inserted == set(ports)
    with pytest.raises(ValueError, match="no module top"):
        runner.top_ports(text.replace("module top(", "module other("))


def test_loopback_lint():
    runner.lint(Loopback(), name="loopback")


def test_registered_reset():
    """The testbench's wrapper: the same ports in the same order, ``rst`` through one
    flip-flop into the renamed core, every other port straight through; lint-clean;
    a Verilog without the top module, or with a port it cannot parse, is refused."""
    text = runner.verilog(Loopback())
    out = runner.registered_reset(text)
    def ports(verilog):
        head = re.search(r"^module top\((.*?)\);", verilog, re.S | re.M).group(1)
        return [p.strip() for p in head.split(",")]
    assert "rst" in ports(text) and ports(out) == ports(text)
    conns = re.search(rf"{runner.DUT} dut \((.*)\);", out).group(1).split(", ")
    assert conns == [f".{p}({'rst_q' if p == 'rst' else p})" for p in ports(text)]
    assert "always @(posedge clk) rst_q <= rst;" in out
    assert out.count("module top(") == 1 and out.count(f"module {runner.DUT}(") == 1
    runner.lint(Loopback(), name="loopback-rr", reset_registered=True)
    with pytest.raises(ValueError, match="no module top"):
        runner.registered_reset(text.replace("module top(", "module other("))
    with pytest.raises(ValueError, match="one declaration per line"):
        runner.registered_reset(text.replace("  input rst;", "  input rst, rst2;"))


@pytest.mark.parametrize("stall", ["none", "random"])
def test_run_stream(stall):
    """The generic stream runner: columns in, columns and cycles out."""
    rng = np.random.default_rng(8)
    n = 200
    a, b = rng.integers(-256, 256, n), rng.integers(0, 32, (n, 3))
    res = runner.run_stream(Loopback(), name="loopback", layout_in=LAYOUT, layout_out=LAYOUT,
                            inputs={"a": a, "b": b, "last": np.arange(n) == n - 1},
                            stall_in=stall, stall_out=stall, scale=2)
    assert np.array_equal(res.out["a"], (a + 1 + 256) % 512 - 256)
    assert np.array_equal(res.out["b"], b)
    assert np.array_equal(res.out["last"], np.arange(n) == n - 1)
    if stall == "none":
        assert set(res.latency) == {2}
