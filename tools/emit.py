"""``make verilog``: the core's Verilog, memory images and data sheet in ``build/verilog/``.

``python -m tauflow.tools.emit`` emits the core for the default configuration (the
paper's parameters, the shipped forest and its TTC calibration) at 320 x 240:

- ``tauflow_core.v``: the whole core, top module ``tauflow_core`` (memories initialised
  in the Verilog itself);
- ``forest/``: the node memory image the core is built with (``tree_NN.hex``,
  ``forest.json``; the same format the AXI4-Lite write port loads at run time);
- ``ttc_boundaries.hex``: the TTC table's divergence boundaries (``cfg.fx.div`` codes,
  two's complement), table index order;
- ``core.md``: parameters, ports, stream formats and the register map (every register
  and field, from the register description :func:`tauflow.rtl.regmap.core_map`);
- ``regs/``: the register description's generated files (:mod:`.regs`: SystemRDL, C
  header, Markdown and HTML documentation, IP-XACT memory map);
- ``core.json``: the parameters above and the core's ports by interface
  (:func:`interfaces`), which ``tauflow.tools.ip`` packages.

``--forest FILE`` builds the core for another forest file (its configuration).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from amaranth.hdl import Shape
from amaranth.lib import wiring

from tauflow.model import fixed
from tauflow.model.config import DEFAULT
from tauflow.model.forest import Forest, ForestError, load_default
from tauflow.model.nodemem import memory_depth, node_word_bits, write_image

from tauflow.rtl.core import ID, VERSION, Core, out_layout
from tauflow.rtl.pipeline import BUILDS
from tauflow.rtl.regmap import IRQ_CAUSES, core_map

from . import regs as regs_files
from .netlist import TOP

__all__ = ["emit", "interfaces", "main"]



def _datasheet(cfg, build, width, height, model, regmap) -> str:
    fx = cfg.fx
    lay = out_layout(cfg, build.debug)
    fields = ", ".join(f"`{n}` bits {f.offset}..{f.offset + f.width - 1}"
                       for n, f in lay if n != "pad")
    cam = (width * build.downsample, height * build.downsample)
    lines = [
        f"# {TOP}: time-to-collision core (Shi et al., Sensors 2019)",
        "",
        f"ID 0x{ID:08x}, version {VERSION[0]}.{VERSION[1]}; generated "
        f"{time.strftime('%Y-%m-%d')} by `make verilog` (`python -m tauflow.tools.emit`).",
        "",
        "## Parameters",
        "",
        "| parameter | value |", "| --- | --- |",
        f"| core frame | {width} x {height} |",
        f"| camera frame | {cam[0]} x {cam[1]} (downsampling {build.downsample}x) |",
        f"| build | `{build.name}`: {build} |",
        f"| frame store | {build.frame_store} |",
        f"| target clock | {build.clock_mhz:g} MHz (constraints/) |",
        f"| DoG | {cfg.dog_size} x {cfg.dog_size}, band {cfg.dog_band} cycle/pixel |",
        f"| temporal | NT = {cfg.nt}, fT = 0, +-{cfg.ft_step:g} .. +-{cfg.ft_step * cfg.ft_count:g} |",
        f"| spatial | NS = {cfg.ns}, fS = {cfg.fs} |",
        f"| features | {cfg.n_features} energies, {cfg.n_inputs} forest inputs ({cfg.feature}"
        f"{', opponent' if cfg.opponent else ''}) per channel |",
        f"| forest | {cfg.n_trees} trees, depth <= {cfg.max_depth}, "
        f"{memory_depth(cfg)} x {node_word_bits(cfg)}-bit words per tree |",
        f"| TTC table | {len(cfg.ttc_table)} entries, {cfg.ttc_table[0]:g}..{cfg.ttc_table[-1]:g} s;"
        f" code {fixed.NO_COLLISION(cfg)} no collision, {fixed.INVALID(cfg)} invalid |",
        f"| TTC calibration | {model.cal if model.cal is not None else 'none'} |",
        f"| formats | {fx} |",
        "",
        "## Ports",
        "",
        "One clock `clk`, synchronous active-high reset `rst`.",
        "",
        "- `s_axis__*`: AXI4-Stream video in, `tdata` 8-bit gray pixel, `tuser` start of "
        "frame on the first pixel, `tlast` end of line.",
        f"- `m_axis__*`: AXI4-Stream results, {lay.size // 8} byte(s) per beat: {fields}; "
        "one beat per pixel of the core frame, raster order, `tuser` on the first, "
        "`tlast` at the end of each line.",
        "- `s_axil__*`: AXI4-Lite control, 32-bit data, 8-bit byte addresses; unmapped "
        "addresses answer SLVERR.",
    ]
    if build.frame_store == "ddr":
        lines.append("- `m_axi__*`: AXI4 master to the frame history in external memory.")
    lines.append("- `irq`: interrupt, level, active high, while a cause pending in "
                 "`IRQ_PENDING` is enabled in `IRQ_ENABLE` (" + ", ".join(
                     f"`{c}`" for c in IRQ_CAUSES) + ").")
    lines += ["", "## Registers", "", "Generated from the register description (C header, "
              "SystemRDL, IP-XACT, HTML in `regs/`).", "", regmap.markdown(), ""]
    return "\n".join(lines)


def interfaces(core) -> dict:
    """The core's top-level ports by interface, from its signature: member name ->
    ``{"signature": class name, "flow": "in" | "out", "ports": {member path: [Verilog
    port, "in" | "out", width]}}``; a plain port (``irq``) has the path ``""``.  The flow
    is the member's as the core sees it (``In``: the core is the interface's slave or
    sink).  Verilog port names are Amaranth's: the path joined by ``__``."""
    out = {}
    for name, member in core.signature.members.items():
        ports = {}
        for path, m, _ in core.signature.flatten(core):
            if path[0] != name:
                continue
            ports["__".join(path[1:])] = ["__".join(path), m.flow.value.lower(),
                                          Shape.cast(m.shape).width]
        sig = None
        if member.is_signature:
            sig = member.signature
            if isinstance(sig, wiring.FlippedSignature):
                sig = sig.flip()
            sig = type(sig).__name__
        out[name] = {"signature": sig, "flow": member.flow.value.lower(), "ports": ports}
    return out


def emit(out: Path, *, width: int = 320, height: int = 240, build_name: str = "default",
         frame_store: str | None = None, downsample: int | None = None,
         debug: bool = False, forest: Path | None = None) -> dict:
    """Write the core and its files into ``out``; returns what was written (also in
    ``core.json``).  ``forest``: a forest file (``.npz``) instead of the shipped default
    forest; the core then has that forest's configuration."""
    if forest is None:
        cfg = DEFAULT
        the_forest = load_default(cfg)
    else:
        the_forest = Forest.load(forest)
        cfg = the_forest.config
    build = BUILDS[build_name]
    changes = {"debug": debug}
    if frame_store is not None:
        changes["frame_store"] = frame_store
    if downsample is not None:
        changes["downsample"] = downsample
    build = build.replace(**changes)
    core = Core.from_forest(the_forest, cfg=cfg, width=width, height=height, build=build)
    model = core.model
    from amaranth.back import verilog
    out.mkdir(parents=True, exist_ok=True)
    text = verilog.convert(core, name=TOP, emit_src=False)
    (out / f"{TOP}.v").write_text(text)
    write_image(model.qforest, out / "forest")
    b = fixed.ttc_boundaries(cfg, model.cal)
    mask = (1 << cfg.fx.div.width) - 1
    digits = (cfg.fx.div.width + 3) // 4
    (out / "ttc_boundaries.hex").write_text("".join(f"{int(v) & mask:0{digits}x}\n" for v in b))
    regmap = core_map(cfg)
    (out / "core.md").write_text(_datasheet(cfg, build, width, height, model, regmap))
    regs_files.export(out / "regs", regmap)
    info = {"top": TOP, "width": width, "height": height, "build": build.name,
            "frame_store": build.frame_store, "downsample": build.downsample,
            "debug": build.debug, "clock_mhz": build.clock_mhz, "config": cfg.name,
            "verilog_bytes": len(text), "interfaces": interfaces(core)}
    (out / "core.json").write_text(json.dumps(info, indent=1) + "\n")
    return info


def add_core_arguments(p: argparse.ArgumentParser) -> None:
    """The options that choose the core: ``--size``, ``--build``, ``--frame-store``,
    ``--downsample``, ``--debug``, ``--forest`` (:func:`core_options` reads them)."""
    p.add_argument("--size", default="320x240", help="core frame WxH (default 320x240)")
    p.add_argument("--build", default="default", choices=sorted(BUILDS))
    p.add_argument("--frame-store", choices=["onchip", "ddr"])
    p.add_argument("--downsample", type=int, choices=[1, 2, 4])
    p.add_argument("--debug", action="store_true", help="results carry vx, vy, div_s")
    p.add_argument("--forest", help="a forest file (.npz) instead of the shipped one")


def core_options(a) -> dict:
    """:func:`emit`'s keyword arguments from :func:`add_core_arguments`' options;
    ``ValueError`` for a ``--size`` that is not ``WxH``."""
    try:
        w, h = (int(v) for v in a.size.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size must be WxH, got {a.size!r}") from None
    return dict(width=w, height=h, build_name=a.build, frame_store=a.frame_store,
                downsample=a.downsample, debug=a.debug, forest=a.forest)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tauflow.tools.emit", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="build/verilog")
    add_core_arguments(p)
    a = p.parse_args(argv)
    try:
        opts = core_options(a)
        w, h = opts["width"], opts["height"]
        info = emit(Path(a.out), **opts)
    except (ValueError, ForestError, OSError) as e:
        print(f"tauflow emit: {e}", file=sys.stderr)
        return 2
    print(f"{a.out}/{TOP}.v: {info['verilog_bytes']:,} bytes ({info['build']} build, "
          f"{w}x{h}, frame store {info['frame_store']}, downsampling {info['downsample']}x); "
          f"forest/, ttc_boundaries.hex, core.md, regs/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
