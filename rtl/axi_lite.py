"""AXI4-Lite slave register block: the control interface of the core, built from a table."""

from __future__ import annotations

import keyword
import re
from dataclasses import dataclass

from amaranth.hdl import Cat, Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out
from amaranth.utils import exact_log2

__all__ = ["ACCESS", "OKAY", "SLVERR", "AxiLiteSignature", "Reg", "Registers", "check_name",
           "register_map"]

#: Register access kinds (see :class:`Reg`).
ACCESS = ("ro", "rw", "wo", "w1c")
#: AXI response codes used by :class:`Registers` (``bresp`` / ``rresp``).
OKAY, SLVERR = 0b00, 0b10

_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


def check_name(what: str, name) -> None:
    """``ValueError`` unless ``name`` is a plain identifier (a letter, then letters,
    digits and ``_``; not a Python keyword): register and field names become C, Python
    and SystemRDL identifiers."""
    if not isinstance(name, str) or not _NAME.fullmatch(name) or keyword.iskeyword(name):
        raise ValueError(f"{what} name {name!r} is not a plain identifier")


class AxiLiteSignature(wiring.Signature):
    """Signature of an AXI4-Lite interface, as seen by the master (``Out``: driven by the
    master).  A slave takes ``In(AxiLiteSignature(...))``; Amaranth names the members of a
    port ``bus`` ``bus__awaddr``, ``bus__awvalid``, ... in the Verilog, which cocotbext-axi
    finds with ``AxiLiteBus.from_prefix(dut, "bus", bus_separator="__")``.

    Parameters
    ----------
    addr_width : int
        Width of ``awaddr`` / ``araddr`` (byte addresses).
    data_width : int
        Width of ``wdata`` / ``rdata``: 32 or 64 (AXI4-Lite allows no other).

    Members
    -------
    awaddr : Out(addr_width)
        Write address (byte address).
    awprot : Out(3)
        Write protection type.
    awvalid : Out(1)
    awready : In(1)
        Write address handshake.
    wdata : Out(data_width)
        Write data.
    wstrb : Out(data_width // 8)
        Write strobes, one per byte lane of ``wdata``.
    wvalid : Out(1)
    wready : In(1)
        Write data handshake.
    bresp : In(2)
        Write response (``0b00`` OKAY, ``0b10`` SLVERR).
    bvalid : In(1)
    bready : Out(1)
        Write response handshake.
    araddr : Out(addr_width)
        Read address (byte address).
    arprot : Out(3)
        Read protection type.
    arvalid : Out(1)
    arready : In(1)
        Read address handshake.
    rdata : In(data_width)
        Read data.
    rresp : In(2)
        Read response.
    rvalid : In(1)
    rready : Out(1)
        Read data handshake.
    """

    def __init__(self, *, addr_width: int, data_width: int = 32):
        if not isinstance(addr_width, int) or addr_width < 1:
            raise TypeError(f"addr_width must be a positive integer, not {addr_width!r}")
        if data_width not in (32, 64):
            raise ValueError(f"AXI4-Lite data_width must be 32 or 64, not {data_width!r}")
        self._addr_width = addr_width
        self._data_width = data_width
        super().__init__({
            "awaddr": Out(addr_width), "awprot": Out(3), "awvalid": Out(1), "awready": In(1),
            "wdata": Out(data_width), "wstrb": Out(data_width // 8), "wvalid": Out(1),
            "wready": In(1),
            "bresp": In(2), "bvalid": In(1), "bready": Out(1),
            "araddr": Out(addr_width), "arprot": Out(3), "arvalid": Out(1), "arready": In(1),
            "rdata": In(data_width), "rresp": In(2), "rvalid": In(1), "rready": Out(1),
        })

    @property
    def addr_width(self) -> int:
        return self._addr_width

    @property
    def data_width(self) -> int:
        return self._data_width

    def __eq__(self, other):
        return (type(other) is type(self) and other.addr_width == self.addr_width and
                other.data_width == self.data_width)

    def __repr__(self):
        return (f"AxiLiteSignature(addr_width={self._addr_width}, "
                f"data_width={self._data_width})")


@dataclass(frozen=True)
class Reg:
    """One register of a :class:`Registers` table.

    Parameters
    ----------
    name : str
        Register name (``[A-Za-z][A-Za-z0-9_]*``); names its ports.
    offset : int
        Byte address, a multiple of the bus width in bytes (4 at 32 bits).
    access : str
        ``"ro"``: read-only, value from the input port ``<name>``.
        ``"rw"``: held register, value on the output port ``<name>``, readable back.
        ``"wo"``: write-only strobe register: the written value on the output port
        ``<name>`` and a one-cycle pulse on ``<name>_we`` per write; reads return 0.
        ``"w1c"``: sticky status bits: set by the input port ``<name>_set`` (any
        cycle), cleared by writing 1 (set wins over clear in the same cycle); the
        value is readable and on the output port ``<name>``.
    width : int
        Bits (at most the bus width); the register is bits ``[0:width]`` of the word,
        the rest reads 0 and ignores writes.
    init : int
        Reset value (``rw`` only; the other kinds reset to 0).
    doc : str
        One-line description, for :func:`register_map`.
    """

    name: str
    offset: int
    access: str
    width: int = 32
    init: int = 0
    doc: str = ""

    def __post_init__(self):
        check_name("register", self.name)
        if self.access not in ACCESS:
            raise ValueError(f"register {self.name}: access {self.access!r} is not one of "
                             f"{ACCESS}")
        if not isinstance(self.offset, int) or self.offset < 0:
            raise ValueError(f"register {self.name}: offset {self.offset!r} is not a "
                             f"non-negative integer")
        if not isinstance(self.width, int) or self.width < 1:
            raise ValueError(f"register {self.name}: width {self.width!r} is not a "
                             f"positive integer")
        if not isinstance(self.init, int) or not 0 <= self.init < 1 << self.width:
            raise ValueError(f"register {self.name}: init {self.init!r} does not fit "
                             f"{self.width} unsigned bits")
        if self.init and self.access != "rw":
            raise ValueError(f"register {self.name}: init is only for rw registers, "
                             f"not {self.access}")
        if "\n" in self.doc:
            raise ValueError(f"register {self.name}: doc must be one line")

    def ports(self) -> dict:
        """The ports this register adds to :class:`Registers` (name: ``In`` / ``Out``)."""
        w = self.width
        if self.access == "ro":
            return {self.name: In(w)}
        if self.access == "rw":
            return {self.name: Out(w, init=self.init)}
        if self.access == "wo":
            return {self.name: Out(w), f"{self.name}_we": Out(1)}
        return {self.name: Out(w), f"{self.name}_set": In(w)}


def _check_table(regs, addr_width: int, data_width: int) -> None:
    nbytes = data_width // 8
    by_name, by_offset = {}, {}
    for r in regs:
        if not isinstance(r, Reg):
            raise TypeError(f"register table entries must be Reg, not {r!r}")
        if r.name in by_name:
            raise ValueError(f"duplicate register name {r.name!r}")
        if r.offset % nbytes:
            raise ValueError(f"register {r.name}: offset {r.offset:#x} is not a multiple "
                             f"of {nbytes} (the {data_width}-bit bus width in bytes)")
        if r.offset + nbytes > 1 << addr_width:
            raise ValueError(f"register {r.name}: offset {r.offset:#x} is beyond the "
                             f"{addr_width}-bit address space")
        if r.offset in by_offset:
            raise ValueError(f"registers {by_offset[r.offset].name} and {r.name} overlap "
                             f"at offset {r.offset:#x}")
        if r.width > data_width:
            raise ValueError(f"register {r.name}: width {r.width} exceeds the data width "
                             f"{data_width}")
        by_name[r.name], by_offset[r.offset] = r, r


class Registers(wiring.Component):
    """AXI4-Lite slave holding a table of registers (:class:`Reg`).

    Timing below counts cycles: a handshake "in cycle k" has valid and ready high in
    cycle k and transfers at the clock edge that ends it.

    Writes: the write address (AW) and data (W) are taken independently, in either
    order or together, each as soon as offered while its holding register is empty
    (``awready`` / ``wready`` are high when idle, and low while one is held).  When both
    are held (and the previous response has been taken, or is being taken), the write
    is performed: with the later of the two handshakes in cycle k, the write happens at
    the edge ending cycle k + 1, and the register's new value, a ``wo`` pulse and
    ``bvalid`` are seen in cycle k + 2.  ``wstrb`` selects the byte lanes written:
    unselected lanes of ``rw`` and ``wo`` registers keep their value, unselected lanes
    of a ``w1c`` write clear nothing.  One write is outstanding at a time (a write
    every 2 cycles with ``bready`` high).

    Reads: ``arready`` is high unless a response is waiting and ``rready`` is low; the
    registered ``rdata`` / ``rresp`` / ``rvalid`` of an AR handshake in cycle k are seen
    in cycle k + 1 (a read every cycle with ``rready`` high).  A read returns the
    value in the cycle of the AR handshake; it has no side effect.

    An address matches a register by its word (``addr // (data_width // 8)``); the
    low address bits are ignored.  Reads and writes of an unmapped word answer SLVERR
    (``0b10``), with ``rdata`` 0 and no side effect; mapped ones OKAY.  ``awprot`` /
    ``arprot`` are ignored.  ``valid`` never depends on ``ready``.

    Parameters
    ----------
    regs : iterable of Reg
        The register table.  Raises ``ValueError`` for duplicate names, offsets not
        aligned to the bus width, two registers at one offset, offsets beyond the
        address space, widths over ``data_width``, or port names that collide.
    addr_width : int
        Byte address width of the bus.
    data_width : int
        Bus data width, 32 or 64.

    Attributes
    ----------
    bus : In(AxiLiteSignature(addr_width=addr_width, data_width=data_width))
        The AXI4-Lite slave port (Verilog ``bus__awaddr``, ...).
    <name> : In(width)
        ``ro`` register: its value, sampled at the AR handshake.
    <name> : Out(width)
        ``rw`` register: its value (reset ``init``), new from cycle k + 2 of a write
        (see above).
    <name> : Out(width), <name>_we : Out(1)
        ``wo`` register: the last value written (reset 0), and a one-cycle pulse in
        the first cycle of the new value (cycle k + 2 of the write), one per write.
    <name> : Out(width), <name>_set : In(width)
        ``w1c`` register: the sticky bits (reset 0).  A 1 on ``<name>_set`` in cycle j
        sets its bit from cycle j + 1 (an AR handshake in cycle j + 1 reads it); a
        write of 1 clears it from cycle k + 2, unless ``<name>_set`` holds it in
        cycle k + 1, the cycle the write is performed (set wins).
    """

    def __new__(cls, regs, *, addr_width: int = 8, data_width: int = 32):
        # The table is checked before the object exists: an elaboratable whose
        # __init__ raised would be reported as created but never used when collected.
        regs = tuple(regs)
        bus = AxiLiteSignature(addr_width=addr_width, data_width=data_width)
        _check_table(regs, addr_width, data_width)
        members = {"bus": In(bus)}
        for r in regs:
            for port, member in r.ports().items():
                if port in members or port in ("clk", "rst"):
                    raise ValueError(f"register {r.name}: port {port!r} collides with "
                                     f"another port")
                if hasattr(cls, port):
                    raise ValueError(f"register {r.name}: port {port!r} collides with an "
                                     f"attribute of Registers")
                members[port] = member
        self = super().__new__(cls, src_loc_at=1)
        self._regs, self._members = regs, members
        self._addr_width, self._data_width = addr_width, data_width
        return self

    def __init__(self, regs, *, addr_width: int = 8, data_width: int = 32):
        super().__init__(self._members)

    @property
    def regs(self) -> tuple:
        """The register table, as given."""
        return self._regs

    def elaborate(self, platform):
        m = Module()
        bus = self.bus
        dw = self._data_width
        lsb = exact_log2(dw // 8)

        aw_full, aw_addr = Signal(), Signal(self._addr_width)
        w_full, w_data, w_strb = Signal(), Signal(dw), Signal(dw // 8)
        m.d.comb += [bus.awready.eq(~aw_full), bus.wready.eq(~w_full)]
        with m.If(bus.awvalid & bus.awready):
            m.d.sync += [aw_full.eq(1), aw_addr.eq(bus.awaddr)]
        with m.If(bus.wvalid & bus.wready):
            m.d.sync += [w_full.eq(1), w_data.eq(bus.wdata), w_strb.eq(bus.wstrb)]

        do_write = Signal()
        m.d.comb += do_write.eq(aw_full & w_full & (~bus.bvalid | bus.bready))
        mask = Signal(dw)
        m.d.comb += mask.eq(Cat(s.replicate(8) for s in w_strb))
        waddr = aw_addr[lsb:]
        hits = []
        for r in self._regs:
            hit = Signal(name=f"wr_{r.name}")
            m.d.comb += hit.eq(do_write & (waddr == r.offset >> lsb))
            hits.append(hit)
            port = getattr(self, r.name)
            merged = (port & ~mask[:r.width]) | (w_data[:r.width] & mask[:r.width])
            if r.access in ("rw", "wo"):
                with m.If(hit):
                    m.d.sync += port.eq(merged)
            if r.access == "wo":
                m.d.sync += getattr(self, f"{r.name}_we").eq(hit)
            if r.access == "w1c":
                clear = Mux(hit, w_data[:r.width] & mask[:r.width], 0)
                m.d.sync += port.eq((port & ~clear) | getattr(self, f"{r.name}_set"))

        with m.If(do_write):
            mapped = Cat(*hits).any() if hits else 0
            m.d.sync += [aw_full.eq(0), w_full.eq(0), bus.bvalid.eq(1),
                         bus.bresp.eq(Mux(mapped, OKAY, SLVERR))]
        with m.Elif(bus.bready):
            m.d.sync += bus.bvalid.eq(0)

        m.d.comb += bus.arready.eq(~bus.rvalid | bus.rready)
        with m.If(bus.arvalid & bus.arready):
            m.d.sync += bus.rvalid.eq(1)
            with m.Switch(bus.araddr[lsb:]):
                for r in self._regs:
                    with m.Case(r.offset >> lsb):
                        value = 0 if r.access == "wo" else getattr(self, r.name)
                        m.d.sync += [bus.rdata.eq(value), bus.rresp.eq(OKAY)]
                with m.Default():
                    m.d.sync += [bus.rdata.eq(0), bus.rresp.eq(SLVERR)]
        with m.Elif(bus.rready):
            m.d.sync += bus.rvalid.eq(0)
        return m


def register_map(regs) -> str:
    """The register table as Markdown (offset, name, access, width, reset value,
    description), in offset order, for the documentation.  ``ro`` registers have no
    reset value of their own (``-``)."""
    regs = sorted(regs, key=lambda r: r.offset)
    od = max(2, (max((r.offset for r in regs), default=0).bit_length() + 3) // 4)
    rows = ["| Offset | Name | Access | Width | Reset | Description |",
            "| --- | --- | --- | --- | --- | --- |"]
    for r in regs:
        reset = "-" if r.access == "ro" else f"`0x{r.init:0{(r.width + 3) // 4}x}`"
        doc = r.doc.replace("|", "\\|")
        rows.append(f"| `0x{r.offset:0{od}x}` | `{r.name}` | {r.access} | {r.width} | "
                    f"{reset} | {doc} |")
    return "\n".join(rows) + "\n"
