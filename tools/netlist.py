"""The core's netlist: RTLIL of the core, and its cutting into separately synthesised parts.

:func:`core_netlist` is the RTLIL the Verilog of ``make verilog`` is written from
(Amaranth's Verilog back end is Yosys's ``write_verilog`` of it), cached by a hash of the
sources, the configuration, the build, the frame size and the forest.
:func:`stage_sources` cuts it into parts (each pipeline stage, the register block, the
glue), each small enough for the WebAssembly Yosys.  RTLIL is parsed by its column-0
``module`` / ``end`` lines as Amaranth writes them.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import asdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

__all__ = ['TOP', 'split_modules', 'stage_sources', 'part_top', 'canonical', 'core_netlist']


TOP = "tauflow_core"


_MODULE = re.compile(r"^module\s+(\\\S+|[A-Za-z_][\w$]*)")


def split_modules(text: str) -> dict[str, str]:
    """Module name (without the escaping backslash) -> its text, attributes included,
    from an RTLIL file as Amaranth writes it (``module`` ... ``end`` at column 0)."""
    out: dict[str, str] = {}
    pending: list[str] = []
    cur: list[str] | None = None
    name = None
    for line in text.splitlines(keepends=True):
        if cur is None:
            m = _MODULE.match(line)
            if m:
                name = m.group(1).lstrip("\\")
                cur = pending + [line]
                pending = []
            elif line.startswith("attribute "):
                pending.append(line)
            elif line.strip():
                pending = []
            continue
        cur.append(line)
        if line.rstrip() == "end":
            out[name] = "".join(cur)
            cur = None
    return out


def _stub(text: str) -> str:
    """A black box with the ports of RTLIL module ``text``."""
    lines = text.splitlines()
    head = next(i for i, ln in enumerate(lines) if _MODULE.match(ln))
    ports = [ln for ln in lines[head + 1:]
             if re.match(r"^\s*wire\b.*\b(input|output|inout) \d+\b", ln)]
    return "\n".join(["attribute \\blackbox 1", lines[head], *ports, "end", ""])


#: Parts larger than this (RTLIL characters) are cut into their submodules (and the
#: part's own logic as glue): the whole spatial stage in one run would take most of the
#: WebAssembly Yosys's 4 GB in ABC9.
MAX_PART = 4_000_000


_DATA = re.compile(r"(?:parameter|connect) \\(?:DATA|INIT) \d+'[01xz]+")


def stage_sources(text: str, top: str = TOP, max_part: int = MAX_PART) -> dict[str, str]:
    """The core's RTLIL cut into separately synthesisable parts: each direct submodule
    of ``<top>.pipeline`` (with its own submodules), every other direct submodule of
    ``<top>`` (the register block), and ``glue``: the ``<top>`` and ``<top>.pipeline``
    modules with those parts as black boxes.  A part larger than ``max_part``
    characters is cut the same way: each of its submodules a part, and ``<part>/glue``
    its own module with them as black boxes.  Part name -> RTLIL; a part's top module
    is its name (``<name>/glue``: ``<name>``; ``glue``: ``<top>``)."""
    mods = split_modules(text)
    pipe = f"{top}.pipeline"

    def children(root):
        d = root.count(".") + 1
        return sorted(n for n in mods if n.startswith(root + ".") and n.count(".") == d)

    def under(root):
        return [n for n in mods if n == root or n.startswith(root + ".")]

    parts: dict[str, str] = {}

    def cut(root):
        body = "".join(mods[n] for n in under(root))
        kids = children(root)
        # Memory contents (one long constant each) cost Yosys little: not counted.
        size = len(body) - sum(len(m) for m in _DATA.findall(body))
        if size <= max_part or not kids:
            parts[root] = body
            return
        for k in kids:
            cut(k)
        parts[f"{root}/glue"] = "".join([mods[root]] + [_stub(mods[k]) for k in kids])

    roots = children(pipe) + [n for n in children(top) if n != pipe]
    for r in roots:
        cut(r)
    parts["glue"] = "".join([mods[top], mods[pipe]] + [_stub(mods[r]) for r in roots])
    covered = {top, pipe} | {n for r in roots for n in under(r)}
    if covered != set(mods):
        raise ValueError(f"modules in no part: {sorted(set(mods) - covered)}")
    return parts


def part_top(part: str, top: str = TOP) -> str:
    """The top module of a part of :func:`stage_sources` (RTLIL name)."""
    name = top if part == "glue" else part.removesuffix("/glue")
    return "\\" + name if "." in name else name


_PORT_ID = re.compile(r"\\port\$(\d+)\$")


def canonical(text: str) -> str:
    """``text`` with Amaranth's design-wide port numbers (``\\port$24648$0``)
    renumbered in order of appearance: a stage's netlist then reads the same in every
    core it is part of.  For the cache key only; Yosys reads ``text`` itself."""
    seen: dict[str, int] = {}
    return _PORT_ID.sub(lambda m: f"\\port${seen.setdefault(m.group(1), len(seen))}$",
                        text)


def _source_digest() -> str:
    """Hash of the RTL and model sources (the Verilog cache's key part)."""
    h = hashlib.sha256()
    for folder in ("rtl", "model"):
        for p in sorted((ROOT / folder).glob("*.py")):
            h.update(p.name.encode() + p.read_bytes())
    return h.hexdigest()


def core_netlist(cfg, forest, build, width: int, height: int,
                 cache: Path) -> str:
    """The core's RTLIL (``amaranth.back.rtlil``, top ``tauflow_core``, no source
    attributes): the netlist the Verilog of ``make verilog`` is written from (Amaranth's
    Verilog back end is Yosys's ``write_verilog`` of it).  Yosys synthesises this rather
    than the Verilog, whose memory initialisers (one statement per word: 1.07 million
    for the on-chip frame store) exhaust the 4 GB of the WebAssembly Yosys while it
    parses them; RTLIL keeps each memory's initial content as one constant.  Cached
    under ``cache/`` by a hash of the RTL and model sources, the configuration, the
    build, the frame size and the forest."""
    h = hashlib.sha256(_source_digest().encode())
    h.update(json.dumps([cfg.describe(), asdict(build), width, height], sort_keys=True,
                        default=str).encode())
    for a in (forest.feature, forest.threshold, forest.left, forest.right, forest.value,
              forest.n_nodes):
        h.update(np.ascontiguousarray(a).tobytes())
    path = Path(cache) / f"{build.name}-{build.frame_store}-{width}x{height}-{h.hexdigest()[:16]}.il"
    if path.exists():
        return path.read_text()
    from amaranth.back import rtlil

    from tauflow.rtl.core import Core
    core = Core.from_forest(forest, cfg=cfg, width=width, height=height, build=build)
    text = rtlil.convert(core, name=TOP, emit_src=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return text
