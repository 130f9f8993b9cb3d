"""AXI4 (full) memory-mapped interface signature, and its constant codes."""

from __future__ import annotations

from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

__all__ = ["Axi4Signature", "BURST_FIXED", "BURST_INCR", "BURST_WRAP", "OKAY", "EXOKAY",
           "SLVERR", "DECERR"]

#: Burst types (``awburst`` / ``arburst``).
BURST_FIXED, BURST_INCR, BURST_WRAP = 0b00, 0b01, 0b10
#: Response codes (``bresp`` / ``rresp``).
OKAY, EXOKAY, SLVERR, DECERR = 0b00, 0b01, 0b10, 0b11


class Axi4Signature(wiring.Signature):
    """Signature of an AXI4 interface, as seen by the master (``Out``: driven by the
    master).  A master takes ``Out(Axi4Signature(...))``, a slave ``In(...)``.  Amaranth
    names the members of a port ``m_axi`` ``m_axi__awaddr``, ``m_axi__awvalid``, ... in
    the Verilog, which cocotbext-axi finds with
    ``AxiBus.from_prefix(dut, "m_axi", bus_separator="__")``.  No ``*region`` / ``*user``
    signals (optional in AXI4; an interconnect ties them off).

    Parameters
    ----------
    addr_width : int
        Width of ``awaddr`` / ``araddr`` (byte addresses).
    data_width : int
        Width of ``wdata`` / ``rdata``: a power of two, 8 to 1024.
    id_width : int
        Width of the transaction IDs ``awid``, ``bid``, ``arid``, ``rid`` (at least 1).

    Members
    -------
    awid, awaddr : Out(id_width), Out(addr_width)
        Write burst ID and start byte address.
    awlen, awsize, awburst : Out(8), Out(3), Out(2)
        Beats minus one, log2 of the bytes per beat, burst type (:data:`BURST_INCR`).
    awlock, awcache, awprot, awqos : Out(1), Out(4), Out(3), Out(4)
        Exclusive access, memory type, protection, quality of service.
    awvalid : Out(1)
    awready : In(1)
        Write address handshake.
    wdata, wstrb, wlast : Out(data_width), Out(data_width // 8), Out(1)
        Write data, byte strobes, last beat of the burst.
    wvalid : Out(1)
    wready : In(1)
        Write data handshake.
    bid, bresp : In(id_width), In(2)
        Write response ID and code (:data:`OKAY`, :data:`SLVERR`, ...).
    bvalid : In(1)
    bready : Out(1)
        Write response handshake.
    arid, araddr, arlen, arsize, arburst, arlock, arcache, arprot, arqos : Out
        Read burst, as for the write address channel.
    arvalid : Out(1)
    arready : In(1)
        Read address handshake.
    rid, rdata, rresp, rlast : In(id_width), In(data_width), In(2), In(1)
        Read data beat: ID, data, response code, last beat of the burst.
    rvalid : In(1)
    rready : Out(1)
        Read data handshake.
    """

    def __init__(self, *, addr_width: int, data_width: int, id_width: int = 1):
        if not isinstance(addr_width, int) or addr_width < 1:
            raise TypeError(f"addr_width must be a positive integer, not {addr_width!r}")
        if (not isinstance(data_width, int) or data_width < 8 or data_width > 1024
                or data_width & (data_width - 1)):
            raise ValueError(f"AXI4 data_width must be a power of two from 8 to 1024, "
                             f"not {data_width!r}")
        if not isinstance(id_width, int) or id_width < 1:
            raise TypeError(f"id_width must be a positive integer, not {id_width!r}")
        self._addr_width = addr_width
        self._data_width = data_width
        self._id_width = id_width
        a, d, i = addr_width, data_width, id_width
        super().__init__({
            "awid": Out(i), "awaddr": Out(a), "awlen": Out(8), "awsize": Out(3),
            "awburst": Out(2), "awlock": Out(1), "awcache": Out(4), "awprot": Out(3),
            "awqos": Out(4), "awvalid": Out(1), "awready": In(1),
            "wdata": Out(d), "wstrb": Out(d // 8), "wlast": Out(1), "wvalid": Out(1),
            "wready": In(1),
            "bid": In(i), "bresp": In(2), "bvalid": In(1), "bready": Out(1),
            "arid": Out(i), "araddr": Out(a), "arlen": Out(8), "arsize": Out(3),
            "arburst": Out(2), "arlock": Out(1), "arcache": Out(4), "arprot": Out(3),
            "arqos": Out(4), "arvalid": Out(1), "arready": In(1),
            "rid": In(i), "rdata": In(d), "rresp": In(2), "rlast": In(1), "rvalid": In(1),
            "rready": Out(1),
        })

    @property
    def addr_width(self) -> int:
        return self._addr_width

    @property
    def data_width(self) -> int:
        return self._data_width

    @property
    def id_width(self) -> int:
        return self._id_width

    def __eq__(self, other):
        return (type(other) is type(self) and other.addr_width == self.addr_width and
                other.data_width == self.data_width and other.id_width == self.id_width)

    def __hash__(self):
        return hash((type(self), self._addr_width, self._data_width, self._id_width))

    def __repr__(self):
        return (f"Axi4Signature(addr_width={self._addr_width}, "
                f"data_width={self._data_width}, id_width={self._id_width})")
