"""The register description's generated files: SystemRDL, C header, Markdown, HTML, IP-XACT.

``python -m tauflow.tools.regs --out DIR`` (and ``make verilog``, into
``build/verilog/regs/``) writes, for the default configuration (or the configuration
of ``--forest``), from :func:`tauflow.rtl.regmap.core_map`:

- ``tauflow.rdl``: the map as SystemRDL 2.0 (:meth:`~tauflow.rtl.regmap.RegisterMap.systemrdl`),
  compiled here by ``systemrdl-compiler``; the files below are made from the compiled
  model by the PeakRDL exporters;
- ``tauflow_regs.h``: C header (PeakRDL-cheader): per field ``TAUFLOW__<REG>__<FIELD>_bm``
  (mask), ``_bp`` (bit position), ``_bw`` (width), ``_reset`` (rw fields), and the
  register block as the packed struct ``tauflow_t`` (one ``uint32_t`` per register, in
  offset order, gaps as reserved words);
- ``registers.md``: Markdown register documentation (PeakRDL-markdown);
- ``html/``: HTML register documentation (PeakRDL-html; ``html/index.html``);
- ``tauflow_regs.xml``: the IP-XACT memory map (PeakRDL-ipxact), IEEE 1685-2009, the
  schema Vivado's IP packager reads.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tauflow.rtl.regmap import RegisterMap, core_map

__all__ = ["FILES", "compile_rdl", "export", "main"]

#: What :func:`export` writes, by kind.
FILES = {"rdl": "tauflow.rdl", "c": "tauflow_regs.h", "md": "registers.md",
         "html": "html", "ipxact": "tauflow_regs.xml"}
#: IP-XACT vendor, library and version (VLNV) of the register map's component.
VLNV = ("tauflow.example", "tauflow", "tauflow_core", "1.0")


def compile_rdl(path: Path):
    """The elaborated ``systemrdl-compiler`` model (its ``RootNode``) of a SystemRDL
    file.  Raises ``ValueError`` with the compiler's first message if it does not
    compile or warns."""
    from systemrdl import RDLCompileError, RDLCompiler
    from systemrdl.messages import MessagePrinter, Severity

    class _Collect(MessagePrinter):
        def __init__(self):
            self.messages = []

        def print_message(self, severity, text, src_ref):
            self.messages.append((severity, text))

    printer = _Collect()
    rdlc = RDLCompiler(message_printer=printer)
    try:
        rdlc.compile_file(str(path))
        root = rdlc.elaborate()
    except RDLCompileError:
        root = None
    bad = [t for sev, t in printer.messages if sev >= Severity.WARNING]
    if root is None or bad:
        raise ValueError(f"{path}: SystemRDL does not compile cleanly: "
                         f"{bad[0] if bad else 'no message'}")
    return root


def export(out: Path, regmap: RegisterMap | None = None) -> dict[str, Path]:
    """Write :data:`FILES` into ``out`` for ``regmap`` (default: the core's map for the
    default configuration); returns kind -> path."""
    from peakrdl_cheader.exporter import CHeaderExporter
    from peakrdl_html.exporter import HTMLExporter
    from peakrdl_ipxact.exporter import IPXACTExporter, Standard
    from peakrdl_markdown.exporter import MarkdownExporter

    if regmap is None:
        from tauflow.model.config import DEFAULT
        regmap = core_map(DEFAULT)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {k: out / v for k, v in FILES.items()}
    paths["rdl"].write_text(regmap.systemrdl())
    top = compile_rdl(paths["rdl"]).top
    CHeaderExporter().export(top, str(paths["c"]))
    MarkdownExporter().export(top, str(paths["md"]), input_files=[FILES["rdl"]])
    HTMLExporter().export(top, str(paths["html"]), title=f"{regmap.name} registers")
    vendor, library, name, version = VLNV
    IPXACTExporter(vendor=vendor, library=library, version=version,
                   standard=Standard.IEEE_1685_2009).export(
        top, str(paths["ipxact"]), component_name=name)
    return paths


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tauflow.tools.regs", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="build/regs")
    p.add_argument("--forest", help="a forest file (.npz): its configuration's map")
    a = p.parse_args(argv)
    from tauflow.model.forest import Forest, ForestError
    try:
        regmap = None
        if a.forest:
            regmap = core_map(Forest.load(a.forest).config)
        paths = export(Path(a.out), regmap)
    except (ValueError, ForestError, OSError) as e:
        print(f"tauflow regs: {e}", file=sys.stderr)
        return 2
    print(", ".join(str(v) for v in paths.values()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
