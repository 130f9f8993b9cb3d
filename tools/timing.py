"""Timing evidence from a synthesised 7-series netlist: logic levels, DSP48E1 and block
RAM registers (the ECP5 place-and-route cross-check is :mod:`.ecp5`).

:func:`analyse` reads the Yosys JSON netlist (``write_json``) of one part that
``synth_xilinx`` mapped, one cell at a time (:func:`read_netlist`: big parts write
100 MB and more), and returns a small summary that :func:`~.synthesis.synthesize`
stores in ``result.json``:

``levels``
    For every endpoint (a flip-flop, DSP48E1, RAMB18E1 / RAMB36E1, or the write side
    of a LUT RAM / shift register: one per cell, its deepest data or control input; clock
    pins excluded), the logic levels on its deepest combinational path from a start
    point (a flip-flop, DSP or block RAM output, an input port, a constant).  Levels are
    counted as Vivado counts them: each LUT1..LUT6, INV, MUXF7, MUXF8 and CARRY4 cell on
    the path is one level, so an n-cell carry chain is n levels (a 32-bit add: one LUT
    and eight CARRY4, nine levels).  A LUT RAM's or SRL's asynchronous read (address to
    data) is one level.  ``histogram`` (levels -> endpoints), ``max``, ``endpoints``;
    ``lut_max``: the deepest path counting LUT / MUXF levels only (CARRY4 as zero: the
    carry chain is fast, about 0.1 ns a cell against about 0.5 ns for a LUT and its net);
    ``ports_max``: the deepest path to an output port (it continues in the next part:
    parts are synthesised apart, so this is half a path).
``dsp``
    Every DSP48E1: how many use their A / B input registers (``AREG`` / ``BREG`` >= 1),
    ``ACASCREG``, the pre-adder's ``ADREG`` and ``DREG`` (of those using the D port),
    ``CREG`` (of those using C), the multiplier register ``MREG`` and the output
    register ``PREG``; ``inputs_registered``: A and B (and D when used) each in the
    DSP's registers or straight from fabric flip-flops (zero levels; a part's input port
    does not count: what drives it is in another part); ``fully_pipelined``: a multiplier
    with its inputs registered, ``MREG`` = 1 and ``PREG`` = 1 (the DSP48E1 data sheet's
    full speed); ``configs``: counts by register set (``A1 B1 M0 P1``...).
``bram``
    Every used read-data output of a RAMB18E1 / RAMB36E1 (``DOADO`` / ``DOPADOP`` with
    ``DOA_REG``, ``DOBDO`` / ``DOPBDOP`` with ``DOB_REG``): ``do_reg`` in the block's
    output register, ``fabric_reg`` not, but every load a sequential cell's input (a
    flip-flop, DSP or block RAM: zero levels after the block RAM's clock-to-out),
    ``unregistered`` into logic (or to the part's output ports).

These count cells of Yosys's mapping, not Vivado's: Vivado re-synthesises and
retimes, and no routing delay is counted.  :func:`.ecp5.ecp5_fmax` is a routed cross-check on
another architecture (Lattice ECP5 with the open nextpnr-ecp5): a placed and routed
clock figure, still not Xilinx timing.
"""

from __future__ import annotations

import json
from array import array
from collections import Counter
from pathlib import Path

__all__ = ['VERSION', 'read_netlist', 'analyse', 'analyse_file', 'merge', 'LEVEL_CELLS']


#: Version of the summary :func:`analyse` computes: a cached synthesis whose summary has
#: another version is run again (the netlist it was computed from is not kept).
VERSION = 1

#: Cells that are one logic level each (Vivado's count).
LEVEL_CELLS = frozenset({"LUT1", "LUT2", "LUT3", "LUT4", "LUT5", "LUT6", "INV",
                         "MUXF7", "MUXF8", "CARRY4"})

#: Combinational cells of no level (constants, buffers Yosys may leave).
_FREE = frozenset({"GND", "VCC", "BUF", "$buf"})

#: LUT RAM and shift-register cells: the address to data read is one level.
_LUTMEM = frozenset({"RAM32X1S", "RAM32X1D", "RAM32M", "RAM64X1S", "RAM64X1D", "RAM64M",
                     "RAM128X1S", "RAM128X1D", "RAM256X1S", "SRL16E", "SRLC16E",
                     "SRLC32E"})

_CLOCK_PINS = frozenset({"C", "CLK", "WCLK", "CLKARDCLK", "CLKBWRCLK", "G", "I"})

_DSP_REGS = ("AREG", "BREG", "ACASCREG", "BCASCREG", "ADREG", "DREG", "CREG", "MREG",
             "PREG")

_BRAM_OUT = {"DOADO": "DOA_REG", "DOPADOP": "DOA_REG", "DOBDO": "DOB_REG",
             "DOPBDOP": "DOB_REG"}


def _read_address(pin: str) -> bool:
    # RAM32M / RAM64M ADDRA..ADDRD, RAM*X1* A0..A5 / A / DPRA*, SRL A0..A3 / A
    return pin.startswith("A") or pin.startswith("DPRA")


def param(v) -> int | str:
    """A Yosys JSON parameter value: binary digits as an int, else the string (Yosys
    appends a space to a string of binary digits to tell the two apart)."""
    if isinstance(v, int):
        return v
    if v and set(v) <= {"0", "1"}:
        return int(v, 2)
    return v.rstrip(" ") if v.endswith(" ") else v


def read_netlist(path: Path):
    """Yield ``("port", name, port)`` and ``("cell", name, cell)`` for the top module
    of a Yosys ``write_json`` file (the module with the ``top`` attribute, else the
    only one), one at a time: the file is read line by line in Yosys's own layout (one
    object per indentation level of two spaces, a module's attributes before its ports
    and cells), so the netlist is never held whole.  Other layouts are read whole with
    :func:`json.load`."""
    path = Path(path)
    with path.open() as f:
        first, second = f.readline(), f.readline()
        if first.rstrip() != "{" or not second.startswith('  "creator"'):
            f.seek(0)
            yield from _from_dict(json.load(f))
            return
        mod = section = None
        block: list[str] | None = None
        skip = False                  # inside an object not kept (a net name)
        is_top = False
        others: dict[str, list] = {}  # modules without the top attribute, held
        seen_top = False
        for line in f:
            if block is not None or skip:
                if block is not None:
                    block.append(line)
                if line.startswith("        }"):
                    if block is not None:
                        item = json.loads("{" + "".join(block).rstrip().rstrip(",") + "}")
                        ((name, obj),) = item.items()
                        t = (section[:-1], name, obj)
                        if is_top:
                            yield t
                        elif not seen_top:
                            others[mod].append(t)
                    block, skip = None, False
                continue
            ind = len(line) - len(line.lstrip(" "))
            s = line.strip()
            if ind == 4 and s.endswith("{"):
                mod = json.loads(s[:s.rindex(":")])
                section, is_top = None, False
                if not seen_top:
                    others[mod] = []
            elif ind == 6 and s.endswith("{"):
                section = json.loads(s[:s.rindex(":")])
            elif ind == 8 and section == "attributes" and s.startswith('"top":'):
                is_top = seen_top = True
                others.clear()
            elif ind == 8 and s.endswith("{"):
                if section in ("ports", "cells") and (is_top or not seen_top):
                    block = [line]
                else:
                    skip = True
        if not seen_top:
            if len(others) != 1:
                raise ValueError(f"{path}: no top module among {sorted(others)[:5]}")
            yield from next(iter(others.values()))


def _from_dict(d: dict):
    mods = d["modules"]
    top = next((n for n, m in mods.items() if "top" in m.get("attributes", {})),
               next(iter(mods)) if len(mods) == 1 else None)
    if top is None:
        raise ValueError(f"no top module among {sorted(mods)[:5]}")
    for name, p in mods[top].get("ports", {}).items():
        yield "port", name, p
    for name, c in mods[top].get("cells", {}).items():
        yield "cell", name, c


def _bits(v) -> list[int]:
    return [b for b in v if isinstance(b, int)]


def analyse(items) -> dict:
    """Levels, DSP and block RAM summary (see the module docstring) of the netlist
    ``items`` (:func:`read_netlist`'s tuples).  Raises ValueError on a combinational
    loop."""
    types: list[str] = []
    through: list[array] = []     # inputs a level passes (combinational)
    ends: list[array] = []        # inputs that end a path (sequential data / control)
    driver: dict[int, int] = {}   # bit -> cell index (combinational cells only)
    outs_of_port: list[int] = []
    ff_out: set[int] = set()      # bits a flip-flop drives
    dsps, brams = [], []
    unknown: Counter = Counter()
    for kind, name, obj in items:
        if kind == "port":
            if obj["direction"] in ("output", "inout"):
                outs_of_port.extend(_bits(obj["bits"]))
            continue
        t = obj["type"]
        conns = obj.get("connections", {})
        dirs = obj.get("port_directions", {})
        comb = t in LEVEL_CELLS or t in _FREE
        lutmem = t in _LUTMEM
        thr, end, outs = array("q"), array("q"), []
        for pin, bits in conns.items():
            d = dirs.get(pin, "output" if pin in ("O", "Y", "Q") else "input")
            bb = _bits(bits)
            if d == "output":
                outs.extend(bb)
            elif pin in _CLOCK_PINS and not comb:
                continue
            elif comb or (lutmem and _read_address(pin)):
                thr.extend(bb)
                if lutmem:
                    end.extend(bb)          # the write address of a LUT RAM
            else:
                end.extend(bb)
        i = len(types)
        types.append(t)
        through.append(thr)
        ends.append(end)
        if comb or lutmem:
            for b in outs:
                driver[b] = i
        elif t.startswith("FD"):
            ff_out.update(outs)
        if t == "DSP48E1":
            dsps.append((i, {k: param(v) for k, v in obj.get("parameters", {}).items()
                             if k in _DSP_REGS or k.startswith("USE_")},
                         {p: _bits(conns.get(p, [])) for p in ("A", "B", "C", "D")}))
        elif t in ("RAMB18E1", "RAMB36E1"):
            prm = obj.get("parameters", {})
            brams.append((i, {p: _bits(conns.get(p, [])) for p in _BRAM_OUT},
                          {r: param(prm.get(r, "0")) for r in ("DOA_REG", "DOB_REG")}))
        elif not (comb or lutmem or t.startswith("FD") or t.startswith("LD")
                  or t in ("BUFG", "$scopeinfo")):
            unknown[t] += 1

    level = [-1] * len(types)        # Vivado levels of a combinational cell's outputs
    lut = [-1] * len(types)          # the same, CARRY4 as zero

    def depth(b: int) -> tuple[int, int]:
        c = driver.get(b)
        if c is None:
            return 0, 0
        if level[c] < 0:
            _resolve(c)
        return level[c], lut[c]

    def _resolve(start: int) -> None:
        stack = [start]
        level[start] = -2             # on the stack
        while stack:
            c = stack[-1]
            pending = None
            lv = lt = 0
            for b in through[c]:
                d = driver.get(b)
                if d is None:
                    continue
                if level[d] == -1:
                    pending = d
                    break
                if level[d] == -2:
                    raise ValueError(f"combinational loop through a {types[d]} cell")
                lv, lt = max(lv, level[d]), max(lt, lut[d])
            if pending is not None:
                level[pending] = -2
                stack.append(pending)
                continue
            t = types[c]
            w = 1 if t in LEVEL_CELLS or t in _LUTMEM else 0
            level[c] = lv + w
            lut[c] = lt + (0 if t == "CARRY4" else w)
            stack.pop()

    hist: Counter = Counter()
    lut_max = 0
    for i, t in enumerate(types):
        if t in LEVEL_CELLS or t in _FREE or not ends[i]:
            continue
        lv = lt = 0
        for b in ends[i]:
            a, c = depth(b)
            lv, lt = max(lv, a), max(lt, c)
        hist[lv] += 1
        lut_max = max(lut_max, lt)
    ports_max = max((depth(b)[0] for b in outs_of_port), default=0)

    seq_read = set()                 # bits read by a sequential cell
    comb_read = set()                # bits read by a combinational cell
    watch = {b for _, o, _ in brams for bb in o.values() for b in bb}
    for i, t in enumerate(types):
        for b in through[i]:
            if b in watch:
                comb_read.add(b)
        if not (t in LEVEL_CELLS or t in _FREE):
            for b in ends[i]:
                if b in watch and b not in through[i]:
                    seq_read.add(b)
    watch_ports = set(outs_of_port) & watch

    def fabric_reg(bits) -> bool:
        return all(b in ff_out for b in bits)

    dsp = Counter()
    configs: Counter = Counter()
    for i, prm, ins in dsps:
        g = {k: int(prm.get(k, 0)) if isinstance(prm.get(k, 0), int) else 0
             for k in _DSP_REGS}
        mult = prm.get("USE_MULT", "MULTIPLY") != "NONE"
        dport = prm.get("USE_DPORT", "FALSE") == "TRUE"
        dsp["count"] += 1
        dsp["multipliers"] += mult
        for k in ("AREG", "BREG", "ACASCREG", "MREG", "PREG"):
            dsp[k.lower()] += g[k] >= 1
        if dport:
            dsp["use_dport"] += 1
            dsp["adreg"] += g["ADREG"] >= 1
            dsp["dreg"] += g["DREG"] >= 1
        if ins["C"]:
            dsp["use_c"] += 1
            dsp["creg"] += g["CREG"] >= 1
        a_ok = g["AREG"] >= 1 or fabric_reg(ins["A"])
        b_ok = g["BREG"] >= 1 or fabric_reg(ins["B"])
        d_ok = not dport or g["DREG"] >= 1 or fabric_reg(ins["D"])
        reg_in = a_ok and b_ok and d_ok
        dsp["inputs_registered"] += reg_in
        dsp["fully_pipelined"] += mult and reg_in and g["MREG"] == 1 and g["PREG"] == 1
        pre = f" D{g['DREG']} AD{g['ADREG']}" if dport else ""
        configs[f"A{g['AREG']} B{g['BREG']}{pre} M{g['MREG']} P{g['PREG']}"] += 1

    bram = Counter()
    for i, outs, regs in brams:
        bram["count"] += 1
        for side in ("DOA_REG", "DOB_REG"):
            bits = [b for p, r in _BRAM_OUT.items() if r == side for b in outs[p]]
            used = [b for b in bits if b in comb_read or b in seq_read or b in watch_ports]
            if not used:
                continue
            bram["ports_used"] += 1
            if regs[side]:
                bram["do_reg"] += 1
            elif not any(b in comb_read or b in watch_ports for b in used):
                bram["fabric_reg"] += 1
            else:
                bram["unregistered"] += 1
    return {"levels": {"histogram": {str(k): hist[k] for k in sorted(hist)},
                       "max": max(hist, default=0), "endpoints": sum(hist.values()),
                       "lut_max": lut_max, "ports_max": ports_max,
                       "rule": "LUT, INV, MUXF7/8, CARRY4 one level each (Vivado)"},
            "dsp": {k: dsp[k] for k in ("count", "multipliers", "areg", "breg", "acascreg",
                                        "use_dport", "adreg", "dreg", "use_c", "creg",
                                        "mreg", "preg", "inputs_registered",
                                        "fully_pipelined")}
                   | {"configs": dict(configs.most_common())},
            "bram": {k: bram[k] for k in ("count", "ports_used", "do_reg", "fabric_reg",
                                          "unregistered")},
            "unknown": dict(unknown)}


def analyse_file(path: Path) -> dict:
    """:func:`analyse` of a Yosys JSON netlist file."""
    return analyse(read_netlist(path))


def merge(parts) -> dict:
    """Sum of :func:`analyse` summaries (the parts of one core): histograms and counts
    added, maxima taken."""
    hist: Counter = Counter()
    dsp: Counter = Counter()
    configs: Counter = Counter()
    bram: Counter = Counter()
    lv = {"max": 0, "lut_max": 0, "ports_max": 0}
    for p in parts:
        if not p:
            continue
        hist.update({int(k): v for k, v in p["levels"]["histogram"].items()})
        for k in lv:
            lv[k] = max(lv[k], p["levels"][k])
        dsp.update({k: v for k, v in p["dsp"].items() if k != "configs"})
        configs.update(p["dsp"]["configs"])
        bram.update(p["bram"])
    return {"levels": {"histogram": {str(k): hist[k] for k in sorted(hist)},
                       "endpoints": sum(hist.values()), **lv},
            "dsp": dict(dsp) | {"configs": dict(configs.most_common())},
            "bram": dict(bram)}
