"""``make ip``: the core as a Vivado IP package in ``build/ip/``.

``python -m tauflow.tools.ip --out DIR`` runs the emitter (:func:`.emit.emit`, the
options of ``python -m tauflow.tools.emit``) into ``DIR/hdl/`` (or packages an emitted
folder given with ``--from``, without elaborating again) and writes beside it:

- ``component.xml``: IP-XACT, IEEE 1685-2009 (the ``spirit`` schema that Vivado's IP
  packager reads and writes), with Xilinx vendor extensions only in
  ``spirit:vendorExtensions``.  Bus interfaces, one per member of the core's signature
  (``core.json``'s ``interfaces``): ``s_axis`` / ``m_axis`` (``xilinx.com:interface:axis``),
  ``s_axil`` (``aximm``, AXI4-Lite slave, with the register map of the register
  description, the ``spirit:memoryMap`` PeakRDL-ipxact wrote into ``hdl/regs/``),
  ``m_axi`` (``aximm``, AXI4 master with its address space; only in builds with the
  external frame store), ``irq`` (``interrupt``, ``SENSITIVITY LEVEL_HIGH``), and the
  clock ``clk`` (``ASSOCIATED_BUSIF`` every other bus interface, ``ASSOCIATED_RESET``
  ``rst``) and the reset ``rst`` (``POLARITY ACTIVE_HIGH``: synchronous, active high,
  as in the RTL).  A bus interface's logical port is its member's name upper-cased
  (``tdata`` -> ``TDATA``: the AXI signal names).  The core has no HDL parameters (every
  parameter is elaborated in), so the build's parameters are component parameters,
  informational and not configurable;
- ``hdl/tauflow_ip.v``: the top module ``tauflow_ip``, which instantiates
  ``tauflow_core`` and carries ``X_INTERFACE_INFO`` / ``X_INTERFACE_PARAMETER``
  attributes on its ports.  Its port ``a_b`` is the core's ``a__b`` (Amaranth joins a
  member's path with ``__``); ``clk``, ``rst`` and ``irq`` keep their names;
- ``constraints/tauflow_core.xdc``: ``constraints/tauflow_core.xdc`` of the repository
  (the default build's clock on ``clk``), marked for out-of-context runs;
- ``package_ip.tcl``: re-packages ``hdl/`` with ``ipx::package_project`` (the
  alternative to adding this folder as it is to Vivado's IP repository path);
- ``bd_zc706.tcl``: a ZC706 block design: Zynq PS7, AXI VDMA, the core, interconnects,
  the interrupts to the PS;
- ``README.md``: what is here and how to use it.

Vivado is not on the machine this is built on: the Tcl and ``component.xml`` have not
been read by Vivado.  ``component.xml`` is validated against the 1685-2009 schema in the
tests (``tests/test_ip.py``).
"""

from __future__ import annotations

import argparse
import copy
import json
import re
import shutil
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from tauflow.model.forest import ForestError
from tauflow.rtl.pipeline import BUILDS

from . import emit as emitter
from . import regs as regs_files

__all__ = ["SPIRIT", "XILINX", "WRAPPER", "CLOCK", "RESET", "BUS_TYPES", "wrapper_port",
           "verilog_ports", "package", "main"]

#: The IP-XACT 1685-2009 namespace, and Xilinx's vendor-extension namespace.
SPIRIT = "http://www.spiritconsortium.org/XMLSchema/SPIRIT/1685-2009"
XILINX = "http://www.xilinx.com"
#: The wrapper's module name (``spirit:modelName``).
WRAPPER = "tauflow_ip"
#: Amaranth's names of the ``sync`` domain's clock and reset ports.
CLOCK, RESET = "clk", "rst"
#: Signature class -> (Vivado bus definition name, ``PROTOCOL``).
BUS_TYPES = {"AxiStreamSignature": ("axis", None), "AxiLiteSignature": ("aximm", "AXI4LITE"),
             "Axi4Signature": ("aximm", "AXI4")}
#: A plain one-bit output named ``irq`` is the interrupt.
IRQ = "irq"
#: The ZC706's part and board.
ZC706 = {"part": "xc7z045ffg900-2", "board": "xilinx.com:zc706:part0:1.4"}
ROOT = Path(__file__).resolve().parent.parent

ET.register_namespace("spirit", SPIRIT)
ET.register_namespace("xilinx", XILINX)
ET.register_namespace("xsi", "http://www.w3.org/2001/XMLSchema-instance")


def wrapper_port(core_port: str) -> str:
    """The wrapper's name of a core port: Amaranth's ``__`` path separator as ``_``."""
    return core_port.replace("__", "_")


_PORT = re.compile(r"^\s*(input|output|inout)\s+(?:wire\s+|reg\s+)?(?:signed\s+)?"
                   r"(?:\[(\d+):(\d+)\]\s*)?\\?([A-Za-z_][A-Za-z0-9_$]*)\s*[;,)]?\s*$", re.M)


def verilog_ports(text: str, module: str) -> dict[str, tuple[str, int]]:
    """Port name -> (``"in"`` / ``"out"`` / ``"inout"``, width) of ``module`` in Verilog
    ``text``: its ``input`` / ``output`` declarations, one a line (Yosys' and this
    module's own style), ``[msb:0]`` ranges.  Raises ``ValueError`` if the module is
    missing or declares no port."""
    m = re.search(rf"^module\s+{re.escape(module)}\s*\(", text, re.M)
    if m is None:
        raise ValueError(f"no module {module} in the Verilog")
    end = text.find("\nendmodule", m.end())
    body = text[m.end():end if end >= 0 else len(text)]
    ports = {}
    for d, msb, lsb, name in _PORT.findall(body):
        width = int(msb) - int(lsb) + 1 if msb else 1
        ports[name] = ({"input": "in", "output": "out"}.get(d, d), width)
    if not ports:
        raise ValueError(f"module {module} declares no port")
    return ports


def _interfaces(info: dict, ports: dict[str, tuple[str, int]]) -> dict:
    """``core.json``'s interfaces checked against the core's Verilog ports."""
    ifs = info["interfaces"]
    named = set()
    for name, itf in ifs.items():
        for member, (port, flow, width) in itf["ports"].items():
            if ports.get(port) != (flow, width):
                raise ValueError(f"core.json says {port} is {flow} [{width}], the Verilog "
                                 f"says {ports.get(port)}")
            named.add(port)
        if itf["signature"] is None and name != IRQ:
            raise ValueError(f"plain port {name}: only {IRQ} is known")
        if itf["signature"] is not None and itf["signature"] not in BUS_TYPES:
            raise ValueError(f"interface {name}: no bus type for {itf['signature']}")
    rest = set(ports) - named
    if rest != {CLOCK, RESET}:
        raise ValueError(f"ports outside the signature should be {CLOCK}, {RESET}, got "
                         f"{', '.join(sorted(rest))}")
    return ifs


# --- the wrapper ----------------------------------------------------------------------

def _range(width: int) -> str:
    return f"[{width - 1}:0] " if width > 1 else ""


def _attributes(info: dict, ifs: dict) -> dict[str, list[tuple[str, str]]]:
    """Core port -> its ``(attribute, value)`` pairs."""
    busifs = [n for n, i in ifs.items() if i["signature"] is not None]
    attrs = {
        CLOCK: [("X_INTERFACE_INFO", f"xilinx.com:signal:clock:1.0 {CLOCK} CLK"),
                ("X_INTERFACE_PARAMETER", f"ASSOCIATED_BUSIF {':'.join(busifs)}, "
                                          f"ASSOCIATED_RESET {RESET}")],
        RESET: [("X_INTERFACE_INFO", f"xilinx.com:signal:reset:1.0 {RESET} RST"),
                ("X_INTERFACE_PARAMETER", "POLARITY ACTIVE_HIGH")],
    }
    for name, itf in ifs.items():
        if itf["signature"] is None:
            port = itf["ports"][""][0]
            attrs[port] = [("X_INTERFACE_INFO", f"xilinx.com:signal:interrupt:1.0 {name} "
                                                f"INTERRUPT"),
                           ("X_INTERFACE_PARAMETER", "SENSITIVITY LEVEL_HIGH")]
            continue
        bus, protocol = BUS_TYPES[itf["signature"]]
        for k, (member, (port, _, _)) in enumerate(itf["ports"].items()):
            attrs[port] = [("X_INTERFACE_INFO", f"xilinx.com:interface:{bus}:1.0 {name} "
                                                f"{member.upper()}")]
            if k == 0 and protocol:
                attrs[port].append(("X_INTERFACE_PARAMETER", f"PROTOCOL {protocol}"))
    return attrs


def _wrapper(info: dict, ports: dict, ifs: dict) -> str:
    attrs = _attributes(info, ifs)
    order = [CLOCK, RESET] + [p for i in ifs.values() for p, _, _ in i["ports"].values()]
    decl, conn = [], []
    for k, port in enumerate(order):
        d, width = ports[port]
        for a, v in attrs[port]:
            decl.append(f'  (* {a} = "{v}" *)')
        sep = "," if k < len(order) - 1 else ""
        decl.append(f"  {'input' if d == 'in' else 'output'} wire {_range(width)}"
                    f"{wrapper_port(port)}{sep}")
        conn.append(f"    .{port}({wrapper_port(port)}){sep}")
    return "\n".join([
        "// Generated by `python -m tauflow.tools.ip` (make ip); do not edit.",
        f"// {info['top']} with the interface attributes of Vivado's IP Integrator: "
        f"{info['width']}x{info['height']}, {info['build']} build, frame store "
        f"{info['frame_store']}.",
        "`default_nettype none",
        f"module {WRAPPER} (", *decl, ");",
        f"  {info['top']} core (", *conn, "  );",
        "endmodule",
        "`default_nettype wire", ""])


# --- component.xml --------------------------------------------------------------------

def _q(tag: str) -> str:
    prefix, _, name = tag.partition(":")
    return "{" + {"spirit": SPIRIT, "xilinx": XILINX}[prefix] + "}" + name


def _el(parent, tag: str, text=None, **attrs):
    e = ET.SubElement(parent, _q(tag), {_q(k.replace("__", ":")): str(v)
                                        for k, v in attrs.items()})
    if text is not None:
        e.text = str(text)
    return e


def _param(parent, name: str, value, pid: str, resolve: str = "immediate"):
    p = _el(parent, "spirit:parameter")
    _el(p, "spirit:name", name)
    _el(p, "spirit:value", value, spirit__id=pid, spirit__resolve=resolve)


def _busif(parent, name: str, bus: tuple[str, str], mode: str, portmaps: dict,
           params: dict | None = None, ref: tuple[str, str] | None = None):
    b = _el(parent, "spirit:busInterface")
    _el(b, "spirit:name", name)
    lib, bname = bus
    _el(b, "spirit:busType", spirit__vendor="xilinx.com", spirit__library=lib,
        spirit__name=bname, spirit__version="1.0")
    _el(b, "spirit:abstractionType", spirit__vendor="xilinx.com", spirit__library=lib,
        spirit__name=f"{bname}_rtl", spirit__version="1.0")
    m = _el(b, f"spirit:{mode}")
    if ref is not None:
        tag, target = ref
        _el(m, f"spirit:{tag}", **{f"spirit__{tag}": target})
    pms = _el(b, "spirit:portMaps")
    for logical, physical in portmaps.items():
        pm = _el(pms, "spirit:portMap")
        _el(_el(pm, "spirit:logicalPort"), "spirit:name", logical)
        _el(_el(pm, "spirit:physicalPort"), "spirit:name", physical)
    if params:
        ps = _el(b, "spirit:parameters")
        for k, v in params.items():
            _param(ps, k, v, f"BUSIFPARAM_VALUE.{name.upper()}.{k}")
    return b


def _memory_map(regs_xml: Path) -> ET.Element:
    """The ``spirit:memoryMap`` PeakRDL-ipxact wrote for the register description."""
    mm = ET.parse(regs_xml).getroot().find(f"{_q('spirit:memoryMaps')}/{_q('spirit:memoryMap')}")
    if mm is None:
        raise ValueError(f"{regs_xml}: no spirit:memoryMap")
    return copy.deepcopy(mm)


def _component(info: dict, ports: dict, ifs: dict, files: dict[str, list[tuple[str, str]]],
               regs_xml: Path) -> ET.ElementTree:
    vendor, library, name, version = regs_files.VLNV
    c = ET.Element(_q("spirit:component"))
    for tag, v in zip(("vendor", "library", "name", "version"), regs_files.VLNV):
        _el(c, f"spirit:{tag}", v)
    mm = _memory_map(regs_xml)
    mm_name = mm.find(_q("spirit:name")).text
    busifs = _el(c, "spirit:busInterfaces")
    spaces = []
    for iname, itf in ifs.items():
        if itf["signature"] is None:
            (port, _, _), = itf["ports"].values()
            _busif(busifs, iname, ("signal", "interrupt"), "master",
                   {"INTERRUPT": wrapper_port(port)}, {"SENSITIVITY": "LEVEL_HIGH"})
            continue
        bus, protocol = BUS_TYPES[itf["signature"]]
        mode = "slave" if itf["flow"] == "in" else "master"
        ref = None
        if bus == "aximm" and mode == "slave":
            ref = ("memoryMapRef", mm_name)
        elif bus == "aximm":
            ref = ("addressSpaceRef", iname)
            spaces.append((iname, itf))
        _busif(busifs, iname, ("interface", bus), mode,
               {m.upper(): wrapper_port(p) for m, (p, _, _) in itf["ports"].items()},
               {"PROTOCOL": protocol} if protocol else None, ref)
    assoc = ":".join(n for n, i in ifs.items() if i["signature"] is not None)
    _busif(busifs, CLOCK, ("signal", "clock"), "slave", {"CLK": CLOCK},
           {"ASSOCIATED_BUSIF": assoc, "ASSOCIATED_RESET": RESET})
    _busif(busifs, RESET, ("signal", "reset"), "slave", {"RST": RESET},
           {"POLARITY": "ACTIVE_HIGH"})
    if spaces:
        sp = _el(c, "spirit:addressSpaces")
        for iname, itf in spaces:
            a = _el(sp, "spirit:addressSpace")
            _el(a, "spirit:name", iname)
            _el(a, "spirit:range", 1 << itf["ports"]["awaddr"][2])
            _el(a, "spirit:width", itf["ports"]["wdata"][2])
    _el(c, "spirit:memoryMaps").append(mm)
    model = _el(c, "spirit:model")
    views = _el(model, "spirit:views")
    for view, env, fs in (("xilinx_anylanguagesynthesis", ":vivado.xilinx.com:synthesis",
                           "synthesis"),
                          ("xilinx_anylanguagebehavioralsimulation",
                           ":vivado.xilinx.com:simulation", "simulation")):
        v = _el(views, "spirit:view")
        _el(v, "spirit:name", view)
        _el(v, "spirit:envIdentifier", env)
        _el(v, "spirit:language", "Verilog")
        _el(v, "spirit:modelName", WRAPPER)
        _el(_el(v, "spirit:fileSetRef"), "spirit:localName", f"{view}_view_fileset")
    mports = _el(model, "spirit:ports")
    wrapper = verilog_ports(files["wrapper_text"], WRAPPER)
    for pname, (d, width) in wrapper.items():
        p = _el(mports, "spirit:port")
        _el(p, "spirit:name", pname)
        w = _el(p, "spirit:wire")
        _el(w, "spirit:direction", d)
        if width > 1:
            vec = _el(w, "spirit:vector")
            _el(vec, "spirit:left", width - 1)
            _el(vec, "spirit:right", 0)
    filesets = _el(c, "spirit:fileSets")
    for fs_name, entries in files["sets"].items():
        fs = _el(filesets, "spirit:fileSet")
        _el(fs, "spirit:name", fs_name)
        for path, kind in entries:
            f = _el(fs, "spirit:file")
            _el(f, "spirit:name", path)
            if kind == "xdc":
                for t in ("xdc", "USED_IN_implementation", "USED_IN_out_of_context",
                          "USED_IN_synthesis"):
                    _el(f, "spirit:userFileType", t)
            else:
                _el(f, "spirit:fileType", kind)
    _el(c, "spirit:description",
        f"tauflow time-to-collision core (Shi et al., Sensors 2019): AXI4-Stream video in, "
        f"TTC results out, AXI4-Lite control; {info['width']}x{info['height']}, "
        f"{info['build']} build")
    params = _el(c, "spirit:parameters")
    _param(params, "Component_Name", f"{name}_v{version.replace('.', '_')}",
           "PARAM_VALUE.Component_Name", "user")
    for key in ("width", "height", "build", "frame_store", "downsample", "debug",
                "clock_mhz", "config"):
        _param(params, key.upper(), json.dumps(info[key]).strip('"'),
               f"PARAM_VALUE.{key.upper()}")
    ext = _el(_el(c, "spirit:vendorExtensions"), "xilinx:coreExtensions")
    fam = _el(ext, "xilinx:supportedFamilies")
    for family in ("zynq", "kintex7"):
        _el(fam, "xilinx:family", family, xilinx__lifeCycle="Production")
    _el(_el(ext, "xilinx:taxonomies"), "xilinx:taxonomy", "/Video_&_Image_Processing")
    _el(ext, "xilinx:displayName", "tauflow time-to-collision")
    _el(ext, "xilinx:coreRevision", 1)
    ET.indent(c, "  ")
    return ET.ElementTree(c)


# --- Tcl and README -------------------------------------------------------------------

_NO_VIVADO = ("# Vivado is not on the machine that generated this file: it has not been run.\n"
              "# Generated by `python -m tauflow.tools.ip` (make ip); do not edit.\n")


def _package_tcl(info: dict) -> str:
    vendor, library, name, version = regs_files.VLNV
    return _NO_VIVADO + f"""#
# Re-packages the core with Vivado's IP packager from the annotated wrapper (the
# X_INTERFACE_* attributes of hdl/{WRAPPER}.v), into ./packaged.  Not needed to use the
# IP: component.xml next to this file is the package (add this folder to the IP
# repository path).  Run: vivado -mode batch -source package_ip.tcl
set here [file dirname [file normalize [info script]]]
create_project -force tauflow_pkg [file join $here packaged_prj] -part {ZC706['part']}
add_files [list [file join $here hdl {info['top']}.v] [file join $here hdl {WRAPPER}.v]]
add_files -fileset constrs_1 [file join $here constraints tauflow_core.xdc]
set_property USED_IN {{synthesis implementation out_of_context}} [get_files tauflow_core.xdc]
set_property top {WRAPPER} [current_fileset]
update_compile_order -fileset sources_1
ipx::package_project -root_dir [file join $here packaged] -vendor {vendor} \\
    -library {library} -taxonomy /Video_&_Image_Processing -import_files -force
set core [ipx::current_core]
set_property name {name} $core
set_property version {version} $core
set_property display_name {{tauflow time-to-collision}} $core
set_property supported_families {{zynq Production kintex7 Production}} $core
ipx::create_xgui_files $core
ipx::update_checksums $core
ipx::check_integrity $core
ipx::save_core $core
close_project
"""


def _bd_tcl(info: dict, ifs: dict) -> str:
    vendor, library, name, version = regs_files.VLNV
    pixel = ifs["s_axis"]["ports"]["tdata"][2]
    result = ifs["m_axis"]["ports"]["tdata"][2]
    ddr = "m_axi" in ifs
    clock = info["clock_mhz"]
    lines = [_NO_VIVADO + f"""#
# A ZC706 block design: Zynq PS7 (FCLK_CLK0 at {clock:g} MHz, the build's clock), an AXI
# VDMA reading {pixel}-bit pixels from DDR into s_axis and writing the {result}-bit results
# of m_axis back, the core's s_axil and the VDMA's registers on M_AXI_GP0, the memory
# traffic on S_AXI_HP0, the interrupts (core, VDMA) on IRQ_F2P.
# Run: vivado -mode batch -source bd_zc706.tcl
set here [file dirname [file normalize [info script]]]
create_project -force tauflow_zc706 [file join $here zc706_prj] -part {ZC706['part']}
set_property board_part {ZC706['board']} [current_project]
set_property ip_repo_paths $here [current_project]
update_ip_catalog
create_bd_design tauflow
create_bd_cell -type ip -vlnv xilinx.com:ip:processing_system7:5.5 ps7
apply_bd_automation -rule xilinx.com:bd_rule:processing_system7 \\
    -config {{make_external "FIXED_IO, DDR" apply_board_preset "1"}} [get_bd_cells ps7]
set_property -dict [list CONFIG.PCW_FPGA0_PERIPHERAL_FREQMHZ {{{clock:g}}} \\
    CONFIG.PCW_USE_S_AXI_HP0 {{1}} CONFIG.PCW_USE_FABRIC_INTERRUPT {{1}} \\
    CONFIG.PCW_IRQ_F2P_INTR {{1}}] [get_bd_cells ps7]
create_bd_cell -type ip -vlnv xilinx.com:ip:axi_vdma:6.3 vdma
set_property -dict [list CONFIG.c_m_axis_mm2s_tdata_width {{{pixel}}} \\
    CONFIG.c_s_axis_s2mm_tdata_width {{{result}}}] [get_bd_cells vdma]
create_bd_cell -type ip -vlnv {vendor}:{library}:{name}:{version} tauflow
connect_bd_intf_net [get_bd_intf_pins vdma/M_AXIS_MM2S] [get_bd_intf_pins tauflow/s_axis]
connect_bd_intf_net [get_bd_intf_pins tauflow/m_axis] [get_bd_intf_pins vdma/S_AXIS_S2MM]
foreach slave {{vdma/S_AXI_LITE tauflow/s_axil}} {{
    apply_bd_automation -rule xilinx.com:bd_rule:axi4 \\
        -config {{Master "/ps7/M_AXI_GP0" Clk "/ps7/FCLK_CLK0"}} [get_bd_intf_pins $slave]
}}"""]
    masters = ["vdma/M_AXI_MM2S", "vdma/M_AXI_S2MM"] + (["tauflow/m_axi"] if ddr else [])
    lines.append(f"""foreach master {{{' '.join(masters)}}} {{
    apply_bd_automation -rule xilinx.com:bd_rule:axi4 \\
        -config {{Slave "/ps7/S_AXI_HP0" Clk "/ps7/FCLK_CLK0"}} [get_bd_intf_pins $master]
}}
# The automation's processor system reset drives the active-high rst.
connect_bd_net [get_bd_pins tauflow/{CLOCK}] [get_bd_pins ps7/FCLK_CLK0]
connect_bd_net [get_bd_pins tauflow/{RESET}] \\
    [get_bd_pins -of_objects [get_bd_cells rst_ps7*] -filter {{NAME == peripheral_reset}}]
foreach clk {{vdma/m_axis_mm2s_aclk vdma/s_axis_s2mm_aclk}} {{
    connect_bd_net [get_bd_pins $clk] [get_bd_pins ps7/FCLK_CLK0]
}}
create_bd_cell -type ip -vlnv xilinx.com:ip:xlconcat:2.1 irqs
set_property CONFIG.NUM_PORTS {{3}} [get_bd_cells irqs]
connect_bd_net [get_bd_pins tauflow/{IRQ}] [get_bd_pins irqs/In0]
connect_bd_net [get_bd_pins vdma/mm2s_introut] [get_bd_pins irqs/In1]
connect_bd_net [get_bd_pins vdma/s2mm_introut] [get_bd_pins irqs/In2]
connect_bd_net [get_bd_pins irqs/dout] [get_bd_pins ps7/IRQ_F2P]
assign_bd_address
validate_bd_design
save_bd_design
make_wrapper -files [get_files tauflow.bd] -top -import
""")
    return "\n".join(lines)


def _readme(info: dict, ifs: dict) -> str:
    vendor, library, name, version = regs_files.VLNV
    note = ""
    if info["clock_mhz"] != BUILDS["default"].clock_mhz:
        note = (f"\n`constraints/tauflow_core.xdc` constrains `clk` at the default build's "
                f"{BUILDS['default'].clock_mhz:g} MHz; this build's target is "
                f"{info['clock_mhz']:g} MHz: change its period.\n")
    rows = []
    for n, i in ifs.items():
        first = next(iter(i["ports"].values()))[0]
        ports = f"{wrapper_port(n)}_*" if i["signature"] else wrapper_port(first)
        mode = "slave" if i["flow"] == "in" else "master"
        rows.append(f"| `{n}` | {i['signature'] or 'interrupt, level high'} | {mode} | "
                    f"`{ports}` |")
    rows = "\n".join(rows)
    return f"""# tauflow IP package ({vendor}:{library}:{name}:{version})

Generated by `make ip` (`python -m tauflow.tools.ip`): the core at {info['width']}x{info['height']},
{info['build']} build, frame store {info['frame_store']}, downsampling {info['downsample']}x.
**Vivado is not on the machine that generated it: neither `component.xml` nor the Tcl has
been read by Vivado.**  `component.xml` is validated against the IEEE 1685-2009 schema in
the tests.

| file | what |
| --- | --- |
| `component.xml` | IP-XACT 1685-2009 component: bus interfaces, the register map, ports, files |
| `hdl/{WRAPPER}.v` | top module `{WRAPPER}`: the core with `X_INTERFACE_INFO` / `X_INTERFACE_PARAMETER` |
| `hdl/{info['top']}.v` | the core (`make verilog`'s output; memories initialised in the Verilog) |
| `hdl/forest/`, `hdl/ttc_boundaries.hex` | the node memory image the core is built with (the format the AXI4-Lite port loads) and the TTC table |
| `hdl/core.md`, `hdl/regs/` | data sheet; register map as C header, SystemRDL, HTML, Markdown, IP-XACT |
| `constraints/tauflow_core.xdc` | the clock on `clk` and I/O budgets, for out-of-context runs |
| `package_ip.tcl` | re-package `hdl/` with `ipx::package_project` (into `packaged/`) |
| `bd_zc706.tcl` | ZC706 block design: PS7, AXI VDMA, the core, interconnects, interrupts |
{note}
Interfaces (clock `{CLOCK}`, reset `{RESET}` synchronous and active high):

| interface | kind | mode | wrapper ports |
| --- | --- | --- | --- |
{rows}

Use in Vivado: add this folder to the IP repository path
(`set_property ip_repo_paths build/ip [current_project]; update_ip_catalog`), then
instantiate `{vendor}:{library}:{name}:{version}`, or run
`vivado -mode batch -source build/ip/bd_zc706.tcl` for the ZC706 design.
"""


# --- the package ----------------------------------------------------------------------

def package(out: Path, *, source: Path | None = None, **emit_options) -> dict:
    """Write the IP package into ``out``; with ``source`` (a folder ``emit`` wrote) take
    the core from there, else emit it into ``out / "hdl"`` with ``emit_options``.
    Returns kind -> path of what was written."""
    out = Path(out)
    hdl = out / "hdl"
    if source is None:
        info = emitter.emit(hdl, **emit_options)
    else:
        source = Path(source)
        if not (source / "core.json").is_file():
            raise ValueError(f"{source}: no core.json (not a folder emit wrote)")
        if source.resolve() != hdl.resolve():
            if hdl.exists():
                shutil.rmtree(hdl)
            shutil.copytree(source, hdl)
        info = json.loads((hdl / "core.json").read_text())
    if "interfaces" not in info:
        raise ValueError(f"{hdl / 'core.json'}: no interfaces (emitted by an older emit)")
    core_v = (hdl / f"{info['top']}.v").read_text()
    ports = verilog_ports(core_v, info["top"])
    ifs = _interfaces(info, ports)
    text = _wrapper(info, ports, ifs)
    paths = {"wrapper": hdl / f"{WRAPPER}.v"}
    paths["wrapper"].write_text(text)
    (out / "constraints").mkdir(parents=True, exist_ok=True)
    paths["xdc"] = out / "constraints" / "tauflow_core.xdc"
    shutil.copyfile(ROOT / "constraints" / "tauflow_core.xdc", paths["xdc"])
    images = sorted(p.relative_to(out).as_posix() for p in (hdl / "forest").iterdir())
    files = {"wrapper_text": text, "sets": {
        "xilinx_anylanguagesynthesis_view_fileset": [
            (f"hdl/{info['top']}.v", "verilogSource"), (f"hdl/{WRAPPER}.v", "verilogSource"),
            ("constraints/tauflow_core.xdc", "xdc")],
        "xilinx_anylanguagebehavioralsimulation_view_fileset": [
            (f"hdl/{info['top']}.v", "verilogSource"), (f"hdl/{WRAPPER}.v", "verilogSource")],
        "tauflow_memory_images": [(p, "unknown") for p in images]
        + [("hdl/ttc_boundaries.hex", "unknown")],
    }}
    regs_xml = hdl / "regs" / regs_files.FILES["ipxact"]
    paths["component"] = out / "component.xml"
    _component(info, ports, ifs, files, regs_xml).write(
        paths["component"], encoding="UTF-8", xml_declaration=True)
    paths["package_tcl"] = out / "package_ip.tcl"
    paths["package_tcl"].write_text(_package_tcl(info))
    paths["bd_tcl"] = out / "bd_zc706.tcl"
    paths["bd_tcl"].write_text(_bd_tcl(info, ifs))
    paths["readme"] = out / "README.md"
    paths["readme"].write_text(_readme(info, ifs))
    return paths


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tauflow.tools.ip", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="build/ip")
    p.add_argument("--from", dest="source", help="package a folder `tauflow.tools.emit` "
                                                 "wrote instead of emitting the core")
    emitter.add_core_arguments(p)
    a = p.parse_args(argv)
    try:
        opts = {} if a.source else emitter.core_options(a)
        paths = package(Path(a.out), source=a.source, **opts)
    except (ValueError, ForestError, OSError) as e:
        print(f"tauflow ip: {e}", file=sys.stderr)
        return 2
    print(f"{a.out}: " + ", ".join(str(v.relative_to(a.out)) for v in paths.values()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
