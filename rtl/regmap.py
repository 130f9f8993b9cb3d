"""The core's register description: every AXI4-Lite register and every field of it, once.

:func:`core_map` is the one source of truth of the control interface.  Everything else is
made from it: the register block of the RTL (:meth:`RegisterMap.regs` gives the
:class:`~.axi_lite.Reg` table of :class:`~.axi_lite.Registers`), the core's packing of
its read-only words and unpacking of its settings (:meth:`Register.layout`, a
``data.FlexibleLayout`` per register), the drivers' encoding and decoding
(:meth:`Register.encode`, :meth:`Register.decode`), the data sheet's register tables
(:meth:`RegisterMap.markdown`) and the SystemRDL text (:meth:`RegisterMap.systemrdl`)
from which ``tauflow.tools.regs`` generates the C header, the HTML and Markdown
documentation and the IP-XACT register map with the PeakRDL exporters.

Access kinds are those of :class:`~.axi_lite.Reg` and map to SystemRDL as follows:

====== ===================================================================
``ro``  ``sw = r; hw = w;`` (the core drives the value)
``rw``  ``sw = rw; hw = r;`` with the field's reset value
``wo``  ``sw = w; hw = r; swmod;`` (a write pulses ``<name>_we``)
``w1c`` ``sw = rw; hw = r; hwset; onwrite = woclr;`` (sticky, write 1 to clear)
====== ===================================================================

All registers are 32 bits wide (the bus width); bits outside every field read 0 and
ignore writes.
"""

from __future__ import annotations

from dataclasses import dataclass

from amaranth.hdl import unsigned
from amaranth.lib import data

from tauflow.model import fixed
from tauflow.model.config import Config
from tauflow.model.nodemem import node_word_bits

from .axi_lite import ACCESS, Reg, check_name
from .features import Features
from .framer import FrameError

__all__ = ["Field", "Register", "RegisterMap", "core_map", "ID", "VERSION",
           "DATA_WIDTH", "ADDR_WIDTH", "IRQ_CAUSES"]

#: ``ID.id``: four ASCII characters, first in the top byte.
ID = 0x54617546
#: ``VERSION``: major, minor (minor 2: the interrupt registers; 3: BUS_ERRORS).
VERSION = (0, 3)
#: The AXI4-Lite bus: 32-bit data, 8-bit byte addresses.
DATA_WIDTH, ADDR_WIDTH = 32, 8

@dataclass(frozen=True)
class Field:
    """A named bit range ``[lsb, lsb + width)`` of a register.

    ``reset`` is the value after reset (``rw`` registers; the other kinds reset to 0 or
    show what the core drives); ``doc`` one line.
    """

    name: str
    lsb: int
    width: int
    doc: str = ""
    reset: int = 0

    def __post_init__(self):
        check_name("field", self.name)
        if not isinstance(self.lsb, int) or self.lsb < 0:
            raise ValueError(f"field {self.name}: lsb {self.lsb!r} is not a non-negative "
                             f"integer")
        if not isinstance(self.width, int) or self.width < 1:
            raise ValueError(f"field {self.name}: width {self.width!r} is not a positive "
                             f"integer")
        if not isinstance(self.reset, int) or not 0 <= self.reset < 1 << self.width:
            raise ValueError(f"field {self.name}: reset {self.reset!r} does not fit "
                             f"{self.width} unsigned bits")
        if "\n" in self.doc:
            raise ValueError(f"field {self.name}: doc must be one line")

    @property
    def msb(self) -> int:
        return self.lsb + self.width - 1

    @property
    def mask(self) -> int:
        """The field's bits in the register word."""
        return ((1 << self.width) - 1) << self.lsb


@dataclass(frozen=True)
class Register:
    """One 32-bit register: name, byte offset, access kind (:data:`~.axi_lite.ACCESS`),
    its fields (in any order, not overlapping, within the word) and a one-line doc."""

    name: str
    offset: int
    access: str
    fields: tuple[Field, ...]
    doc: str = ""

    def __post_init__(self):
        check_name("register", self.name)
        if self.access not in ACCESS:
            raise ValueError(f"register {self.name}: access {self.access!r} is not one of "
                             f"{ACCESS}")
        if not isinstance(self.offset, int) or self.offset < 0 or self.offset % 4:
            raise ValueError(f"register {self.name}: offset {self.offset!r} is not a "
                             f"non-negative multiple of 4")
        object.__setattr__(self, "fields", tuple(self.fields))
        if not self.fields:
            raise ValueError(f"register {self.name} has no field")
        seen, used = set(), 0
        for f in self.fields:
            if not isinstance(f, Field):
                raise TypeError(f"register {self.name}: fields must be Field, not {f!r}")
            if f.name in seen:
                raise ValueError(f"register {self.name}: duplicate field {f.name!r}")
            if f.msb >= DATA_WIDTH:
                raise ValueError(f"register {self.name}: field {f.name} (bits {f.msb}.."
                                 f"{f.lsb}) is beyond bit {DATA_WIDTH - 1}")
            if used & f.mask:
                raise ValueError(f"register {self.name}: field {f.name} overlaps another")
            if f.reset and self.access != "rw":
                raise ValueError(f"register {self.name}: field {f.name} has a reset value, "
                                 f"but only rw fields have one")
            seen.add(f.name)
            used |= f.mask
        if "\n" in self.doc:
            raise ValueError(f"register {self.name}: doc must be one line")

    @property
    def width(self) -> int:
        """Bits ``[0, width)`` hold every field (the :class:`~.axi_lite.Reg` width)."""
        return max(f.msb for f in self.fields) + 1

    @property
    def reset(self) -> int:
        """The register word after reset (``rw``: the fields' resets; otherwise 0)."""
        return sum(f.reset << f.lsb for f in self.fields)

    def field(self, name: str) -> Field:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"register {self.name} has no field {name!r} (fields: "
                       f"{', '.join(f.name for f in self.fields)})")

    def __getitem__(self, name: str) -> Field:
        return self.field(name)

    def encode(self, **values: int) -> int:
        """The register word with the named fields set (the others 0).  Raises
        ``KeyError`` for an unknown field, ``ValueError`` for a value that does not fit."""
        word = 0
        for name, v in values.items():
            f = self.field(name)
            if not isinstance(v, int) or not 0 <= v < 1 << f.width:
                raise ValueError(f"{self.name}.{name}: {v!r} does not fit {f.width} "
                                 f"unsigned bits")
            word |= v << f.lsb
        return word

    def decode(self, word: int) -> dict[str, int]:
        """Field name -> value of a register word (bits outside the fields ignored)."""
        return {f.name: (int(word) >> f.lsb) & ((1 << f.width) - 1) for f in self.fields}

    def layout(self) -> data.FlexibleLayout:
        """The fields as an Amaranth layout over bits ``[0, width)``: the RTL reads and
        drives the register's port through ``data.View(reg.layout(), port)``."""
        return data.FlexibleLayout(self.width, {
            f.name: data.Field(unsigned(f.width), f.lsb) for f in self.fields})

    def reg(self) -> Reg:
        """The :class:`~.axi_lite.Reg` of the RTL's register block."""
        return Reg(self.name, self.offset, self.access, self.width, init=self.reset,
                   doc=self.doc)


@dataclass(frozen=True)
class RegisterMap:
    """The registers of one AXI4-Lite slave (``data_width`` 32, byte addresses of
    ``addr_width`` bits), in offset order."""

    name: str
    registers: tuple[Register, ...]
    doc: str = ""
    addr_width: int = ADDR_WIDTH

    def __post_init__(self):
        check_name("register map", self.name)
        regs = tuple(sorted(self.registers, key=lambda r: r.offset))
        object.__setattr__(self, "registers", regs)
        names, offsets = set(), set()
        for r in regs:
            if r.name in names:
                raise ValueError(f"duplicate register name {r.name!r}")
            if r.offset in offsets:
                raise ValueError(f"register {r.name}: offset {r.offset:#x} is taken")
            if r.offset + 4 > 1 << self.addr_width:
                raise ValueError(f"register {r.name}: offset {r.offset:#x} is beyond the "
                                 f"{self.addr_width}-bit address space")
            names.add(r.name)
            offsets.add(r.offset)

    def __getitem__(self, name: str) -> Register:
        for r in self.registers:
            if r.name == name:
                return r
        raise KeyError(f"{self.name} has no register {name!r}")

    def __iter__(self):
        return iter(self.registers)

    def regs(self) -> list[Reg]:
        """The :class:`~.axi_lite.Reg` table of the RTL's register block."""
        return [r.reg() for r in self.registers]

    def markdown(self) -> str:
        """The register map as Markdown: one table of the registers (offset, name,
        access, reset word, description), then one table of each register's fields
        (bits, name, reset, description)."""
        od = max(2, ((1 << self.addr_width) - 1).bit_length() // 4)
        rows = ["| Offset | Name | Access | Reset | Description |",
                "| --- | --- | --- | --- | --- |"]
        for r in self.registers:
            reset = "-" if r.access == "ro" else f"`0x{r.reset:08x}`"
            rows.append(f"| `0x{r.offset:0{od}x}` | `{r.name}` | {r.access} | {reset} | "
                        f"{_md(r.doc)} |")
        for r in self.registers:
            rows += ["", f"### `{r.name}` (`0x{r.offset:0{od}x}`, {r.access})", "",
                     "| Bits | Field | Reset | Description |", "| --- | --- | --- | --- |"]
            for f in sorted(r.fields, key=lambda f: -f.lsb):
                bits = f"{f.msb}" if f.width == 1 else f"{f.msb}:{f.lsb}"
                reset = "-" if r.access == "ro" else f"`0x{f.reset:x}`"
                rows.append(f"| {bits} | `{f.name}` | {reset} | {_md(f.doc)} |")
        return "\n".join(rows) + "\n"

    def systemrdl(self) -> str:
        """The map as SystemRDL 2.0 source: one ``addrmap`` named :attr:`name`, one
        ``reg`` per register at its offset, the access kinds as the module docstring
        says."""
        props = {"ro": "sw = r; hw = w;", "rw": "sw = rw; hw = r;",
                 "wo": "sw = w; hw = r; swmod;",
                 "w1c": "sw = rw; hw = r; hwset; onwrite = woclr;"}
        out = [f"// Generated from tauflow.rtl.regmap; do not edit.",
               f"addrmap {self.name} {{",
               f"    name = {_rdl_str(self.name)};",
               f"    desc = {_rdl_str(self.doc)};",
               f"    default regwidth = {DATA_WIDTH};",
               f"    default accesswidth = {DATA_WIDTH};"]
        for r in self.registers:
            out += ["", "    reg {", f"        name = {_rdl_str(r.name)};",
                    f"        desc = {_rdl_str(r.doc)};"]
            for f in r.fields:
                reset = f" = 0x{f.reset:x}" if r.access == "rw" else ""
                out.append(f"        field {{ {props[r.access]} desc = {_rdl_str(f.doc)}; }}"
                           f" {f.name}[{f.msb}:{f.lsb}]{reset};")
            out.append(f"    }} {r.name} @ 0x{r.offset:02X};")
        out.append("};")
        return "\n".join(out) + "\n"


def _md(text: str) -> str:
    return text.replace("|", "\\|")


def _rdl_str(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


#: STATUS: the doc of each malformation bit (:class:`~.framer.FrameError`).
_FRAME_ERROR_DOCS = {
    "SHORT_LINE": "a line ended (tlast) early: padded with zero pixels",
    "LONG_LINE": "a line without tlast on its last pixel: the rest of it dropped",
    "EARLY_SOF": "a frame cut short by the next sof: padded with zero pixels",
    "STRAY": "pixels outside a frame (too many lines, no sof): dropped",
}


def _status_fields() -> list[Field]:
    """STATUS: the framer's malformations (:class:`~.framer.FrameError`, its bits in its
    order), then the frame store's bus error and the dropped forest write."""
    fields = [Field(e.name.lower(), e.value.bit_length() - 1, 1, _FRAME_ERROR_DOCS[e.name])
              for e in FrameError]
    top = max(f.msb for f in fields) + 1
    return fields + [
        Field("bus_error", top, 1, "the external frame store answered an error on m_axi"),
        Field("forest_dropped", top + 1, 1, "a node word written while FOREST_STATUS."
                                            "writable was low was dropped"),
    ]


def core_map(cfg: Config) -> RegisterMap:
    """The core's register map for the configuration ``cfg`` (the threshold's and the
    node word's widths, the threshold's reset value come from it)."""
    thr = Features.threshold_shape(cfg).width
    word = node_word_bits(cfg)
    code = fixed.energy_threshold_code(cfg)
    lo = (1 << DATA_WIDTH) - 1
    F = Field
    regs = [
        Register("ID", 0x00, "ro", [F("id", 0, 32, f'ASCII "{ID.to_bytes(4, "big").decode()}"'
                                                 f" (0x{ID:08x})")],
                 "core identification"),
        Register("VERSION", 0x04, "ro", [F("minor", 0, 16, "minor version"),
                                         F("major", 16, 16, "major version")],
                 "register interface version"),
        Register("FRAME_SIZE", 0x08, "ro", [F("width", 0, 16, "pixels per line"),
                                            F("height", 16, 16, "lines per frame")],
                 "the core's frame (the camera's is BUILD.downsample times larger)"),
        Register("BUILD", 0x0C, "ro", [
            F("nt", 0, 8, "frames of the temporal window"),
            F("n_trees", 8, 8, "trees of the forest"),
            F("downsample", 16, 4, "camera frame / core frame, per axis"),
            F("ddr", 20, 1, "1: the frame history is in external memory (m_axi)"),
            F("debug", 21, 1, "1: results carry vx, vy, div_s"),
            F("ttc_code_bits", 24, 4, "bits of the TTC code"),
        ], "build-time parameters"),
        Register("THRESHOLD_LO", 0x10, "rw", [
            F("code", 0, min(thr, DATA_WIDTH), f"energy threshold code bits "
              f"{min(thr, DATA_WIDTH) - 1}..0 (unsigned, {thr} bits, the channel totals' "
              f"format)", reset=code & lo)],
            "energy threshold, low word; takes effect at the next frame"),
        Register("THRESHOLD_HI", 0x14, "rw", [
            F("code", 0, max(1, thr - DATA_WIDTH), f"energy threshold code bits "
              f"{thr - 1}..{DATA_WIDTH}", reset=code >> DATA_WIDTH)],
            "energy threshold, high word"),
        Register("STATUS", 0x18, "w1c", _status_fields(),
                 "sticky status bits; write 1 to clear"),
        Register("FRAMES_IN", 0x1C, "ro", [F("count", 0, 32, "frames begun at the input "
                                                             "since reset")],
                 "input frame counter"),
        Register("FRAMES_OUT", 0x20, "ro", [F("count", 0, 32, "frames begun at the "
                                                              "output since reset")],
                 "output frame counter"),
        Register("MALFORMED", 0x24, "ro", [F("count", 0, 32, "malformations found since "
                                                             "reset")],
                 "malformation counter"),
        Register("FOREST_ADDR", 0x28, "rw", [F("node", 0, 16, "node index in its tree"),
                                             F("tree", 16, 16, "tree index")],
                 "node memory write address"),
        Register("FOREST_DATA_LO", 0x2C, "rw", [
            F("bits", 0, min(word, DATA_WIDTH), f"node word bits "
              f"{min(word, DATA_WIDTH) - 1}..0")],
            "node word, low bits"),
        Register("FOREST_DATA_HI", 0x30, "wo", [
            F("bits", 0, max(1, word - DATA_WIDTH),
              f"node word bits {word - 1}..{DATA_WIDTH}" if word > DATA_WIDTH else
              f"none: the {word}-bit word is all in FOREST_DATA_LO (write 0)")],
            f"node word, high bits; writing it writes the {word}-bit word at FOREST_ADDR: "
            "with two banks into the inactive one while FOREST_STATUS.writable, else "
            "dropped (STATUS.forest_dropped); with one bank in place, only while no video "
            "streams"),
        Register("FOREST_CTRL", 0x34, "wo", [
            F("commit", 0, 1, "write 1: the inactive bank (the forest written) becomes "
                              "active at the first pixel of the next frame")],
            "forest bank control"),
        Register("FOREST_STATUS", 0x38, "ro", [
            F("pending", 0, 1, "a commit waits for the next frame"),
            F("bank", 1, 1, "the active bank"),
            F("writable", 2, 1, "node words written now are kept"),
            F("overrun", 3, 1, "sticky until reset: a walk was cut after max_depth + 1 "
                               "levels (corrupt forest); its leaf read as 0"),
        ], "forest bank status"),
    ]
    regs += [
        Register("IRQ_ENABLE", 0x3C, "rw", _irq_fields(),
                 "interrupt enables: irq is high while a pending cause is enabled"),
        Register("IRQ_PENDING", 0x40, "w1c", _irq_fields(),
                 "interrupt causes seen (whether enabled or not); write 1 to clear"),
        Register("BUS_ERRORS", 0x44, "ro", [F("count", 0, 32, "error responses on m_axi "
                                                              "since reset: read beats and "
                                                              "write responses other than "
                                                              "OKAY, each counted; stops at "
                                                              "2**32 - 1; 0 without m_axi")],
                 "frame-store bus error counter"),
    ]
    return RegisterMap("tauflow", tuple(regs), "tauflow time-to-collision core: control "
                       "and status (AXI4-Lite, 32-bit data)")


#: The interrupt causes, in bit order (IRQ_ENABLE and IRQ_PENDING).
IRQ_CAUSES = {
    "frame_done": "the last result beat of a frame left m_axis",
    "malformed": "the framer mended a malformed input frame (a STATUS bit 0..3 cause)",
    "bus_error": "the external frame store answered an error response on m_axi (each "
                 "error sets it, as it sets STATUS.bus_error)",
    "forest_committed": "a committed forest became active (FOREST_STATUS.pending fell)",
}


def _irq_fields() -> list[Field]:
    return [Field(name, k, 1, doc) for k, (name, doc) in enumerate(IRQ_CAUSES.items())]
