"""The register description (rtl/regmap.py) and what is made from it (tools/regs.py).

The description's own rules (fields named, in the word, not overlapping; bad input a
clear error); the SystemRDL it exports compiles with ``systemrdl-compiler`` to the same
registers, offsets, fields, access and resets; the generated C header, compiled with
``-Wall -Werror``, gives every field's position, width and mask and every register's
offset; and the RTL's register block, built from the description, answers at the
compiled SystemRDL's addresses with the described resets and exactly the described bits
(``amaranth.sim``).  The core's packing of its words into the fields is checked through
the bus by the core benches (``tests/test_rtl_core.py``, with the Python driver).
"""

from __future__ import annotations

import subprocess

import pytest
from amaranth.sim import Simulator

from tauflow.model.config import DEFAULT
from tauflow.rtl.axi_lite import OKAY, SLVERR, Registers
from tauflow.rtl.regmap import ADDR_WIDTH, Field, Register, RegisterMap, core_map
from tauflow.tools import regs as regs_files

from helpers import small_forest
from test_rtl_axi_lite import Master

#: The access kinds as SystemRDL says them (tauflow.rtl.regmap's table).
RDL_ACCESS = {"ro": ("r", None, False, False), "rw": ("rw", None, False, False),
              "wo": ("w", None, False, True), "w1c": ("rw", "woclr", True, False)}


def configs():
    cfg, _ = small_forest()
    return {"default": DEFAULT, "small": cfg}


@pytest.fixture(scope="module", params=["default", "small"])
def exported(request, tmp_path_factory):
    cfg = configs()[request.param]
    regmap = core_map(cfg)
    out = tmp_path_factory.mktemp(f"regs-{request.param}")
    return regmap, regs_files.export(out, regmap)


@pytest.mark.parametrize("make,match", [
    (lambda: Field("a b", 0, 1), "not a plain identifier"),
    (lambda: Field("a", 0, 0), "width 0"),
    (lambda: Field("a", 0, 2, reset=4), "does not fit"),
    (lambda: Register("R", 0x02, "ro", [Field("a", 0, 1)]), "multiple of 4"),
    (lambda: Register("R", 0, "rx", [Field("a", 0, 1)]), "access 'rx'"),
    (lambda: Register("R", 0, "ro", []), "no field"),
    (lambda: Register("R", 0, "ro", [Field("a", 0, 4), Field("b", 3, 2)]), "overlaps"),
    (lambda: Register("R", 0, "ro", [Field("a", 0, 1), Field("a", 1, 1)]), "duplicate"),
    (lambda: Register("R", 0, "ro", [Field("a", 30, 3)]), "beyond bit 31"),
    (lambda: Register("R", 0, "ro", [Field("a", 0, 3, reset=1)]), "only rw fields"),
    (lambda: RegisterMap("m", (Register("A", 0, "ro", [Field("a", 0, 1)]),
                               Register("B", 0, "ro", [Field("b", 0, 1)]))), "taken"),
    (lambda: RegisterMap("m", (Register("A", 0x100, "ro", [Field("a", 0, 1)]),)),
     "beyond the 8-bit"),
])
def test_description_errors(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_encode_decode():
    reg = core_map(DEFAULT)["BUILD"]
    word = reg.encode(nt=15, n_trees=20, ddr=1, ttc_code_bits=6)
    assert reg.decode(word) == {"nt": 15, "n_trees": 20, "downsample": 0, "ddr": 1,
                                "debug": 0, "ttc_code_bits": 6}
    assert reg.decode(word | ~reg.encode(**{f.name: (1 << f.width) - 1
                                              for f in reg.fields})) == reg.decode(word)
    with pytest.raises(KeyError, match="no field 'trees'"):
        reg.encode(trees=1)
    with pytest.raises(ValueError, match="does not fit 8"):
        reg.encode(nt=256)
    with pytest.raises(KeyError, match="no register 'STATUSS'"):
        core_map(DEFAULT)["STATUSS"]


def test_every_register_and_field_documented():
    regmap = core_map(DEFAULT)
    text = regmap.markdown()
    for r in regmap:
        assert r.doc and f"`{r.name}`" in text
        for f in r.fields:
            assert f.doc and f"`{f.name}`" in text, f"{r.name}.{f.name}"


def test_systemrdl_is_the_description(exported):
    """The exported SystemRDL, compiled, holds exactly the description's registers."""
    regmap, paths = exported
    top = regs_files.compile_rdl(paths["rdl"]).top
    got = {r.inst_name: r for r in top.registers()}
    assert sorted(got) == sorted(r.name for r in regmap)
    for r in regmap:
        node = got[r.name]
        assert node.absolute_address == r.offset, r.name
        assert node.get_property("regwidth") == 32
        fields = {f.inst_name: f for f in node.fields()}
        assert sorted(fields) == sorted(f.name for f in r.fields), r.name
        sw, onwrite, hwset, swmod = RDL_ACCESS[r.access]
        for f in r.fields:
            n = fields[f.name]
            assert (n.lsb, n.msb) == (f.lsb, f.msb), f"{r.name}.{f.name}"
            assert n.get_property("sw").name == sw, f"{r.name}.{f.name}"
            ow = n.get_property("onwrite")
            assert (ow.name if ow else None) == onwrite
            assert n.get_property("hwset") == hwset and n.get_property("swmod") == swmod
            want = f.reset if r.access == "rw" else None
            assert n.get_property("reset") == want, f"{r.name}.{f.name}"
            assert n.get_property("desc") == f.doc


def test_generated_files(exported):
    regmap, paths = exported
    md = paths["md"].read_text()
    xml = paths["ipxact"].read_text()
    assert "1685-2009" in xml and (paths["html"] / "index.html").is_file()
    for r in regmap:
        assert r.name in md and f"<spirit:name>{r.name}</spirit:name>" in xml
        for f in r.fields:
            assert f"<spirit:name>{f.name}</spirit:name>" in xml


def test_c_header(exported, tmp_path):
    """The C header, compiled warning-free, gives the description's numbers."""
    regmap, paths = exported
    lines, want = [], []
    for r in regmap:
        lines.append(f'    printf("%zu\\n", offsetof(tauflow_t, {r.name}));')
        want.append(r.offset)
        for f in r.fields:
            m = f"TAUFLOW__{r.name}__{f.name.upper()}"
            lines.append(f'    printf("%u %u %lu\\n", (unsigned){m}_bp, (unsigned){m}_bw, '
                         f'(unsigned long){m}_bm);')
            want.append(f"{f.lsb} {f.width} {f.mask}")
            if r.access == "rw":
                lines.append(f'    printf("%lu\\n", (unsigned long){m}_reset);')
                want.append(f.reset)
    src = tmp_path / "t.c"
    src.write_text('#include <stddef.h>\n#include <stdio.h>\n#include "tauflow_regs.h"\n'
                   "int main(void) {\n" + "\n".join(lines) + "\n    return 0;\n}\n")
    exe = tmp_path / "t"
    cc = subprocess.run(["cc", "-std=c11", "-Wall", "-Wextra", "-Werror", "-pedantic",
                         f"-I{paths['c'].parent}", str(src), "-o", str(exe)],
                        capture_output=True, text=True, timeout=120)
    assert cc.returncode == 0, cc.stderr
    out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.split("\n")[:-1] == [str(w) for w in want]


def test_register_block_answers_the_description(exported):
    """The RTL's register block (built from the description) at the addresses of the
    compiled SystemRDL: every register OKAY with its reset word, rw registers keep
    exactly their fields' bits, wo registers read 0, every other word SLVERR."""
    regmap, paths = exported
    top = regs_files.compile_rdl(paths["rdl"]).top
    addr = {r.inst_name: r.absolute_address for r in top.registers()}
    dut = Registers(regmap.regs(), addr_width=ADDR_WIDTH)

    async def bench(ctx):
        m = Master(ctx, dut)
        for r in regmap:
            assert await m.read(addr[r.name]) == (r.reset, OKAY), r.name
        for r in regmap:
            if r.access == "rw":
                used = sum(f.mask for f in r.fields)
                assert await m.write(addr[r.name], 0xFFFF_FFFF) == OKAY
                assert await m.read(addr[r.name]) == (used, OKAY), r.name
                assert await m.write(addr[r.name], r.reset) == OKAY
            if r.access == "wo":
                assert await m.write(addr[r.name], 1) == OKAY
                assert await m.read(addr[r.name]) == (0, OKAY), r.name
                assert ctx.get(getattr(dut, r.name)) == 1
        mapped = set(addr.values())
        for a in range(0, 1 << ADDR_WIDTH, 4):
            if a not in mapped:
                assert await m.read(a) == (0, SLVERR), hex(a)

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()


def test_regs_command(tmp_path):
    assert regs_files.main(["--out", str(tmp_path / "r")]) == 0
    assert (tmp_path / "r" / "tauflow_regs.h").is_file()


def test_regs_command_bad_forest(tmp_path, capsys):
    assert regs_files.main(["--out", str(tmp_path), "--forest", str(tmp_path / "no.npz")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tauflow regs: ") and err.count("\n") == 1
