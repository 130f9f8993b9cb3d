"""AXI4-Stream signature of the core's video ports (the Xilinx video convention)."""

from __future__ import annotations

from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

__all__ = ["AxiStreamSignature"]


class AxiStreamSignature(wiring.Signature):
    """AXI4-Stream as seen by the source (``Out`` = driven by the source).

    Members: ``tdata`` (``data_width`` bits, a multiple of 8), ``tvalid``, ``tready``
    (``In``), ``tlast`` (end of line), ``tuser`` (``user_width`` bits; bit 0 start of
    frame).  As a port named ``s_axis`` the Verilog ports are ``s_axis__tdata`` ...:
    cocotbext-axi's ``AxiStreamBus.from_prefix(dut, "s_axis", bus_separator="__")``.

    Parameters
    ----------
    data_width : int
    user_width : int
    """

    def __init__(self, *, data_width: int, user_width: int = 1):
        if data_width < 8 or data_width % 8:
            raise ValueError(f"tdata must be whole bytes, got {data_width} bits")
        self._data_width, self._user_width = data_width, user_width
        super().__init__({"tdata": Out(data_width), "tvalid": Out(1), "tready": In(1),
                          "tlast": Out(1), "tuser": Out(user_width)})

    @property
    def data_width(self) -> int:
        return self._data_width

    @property
    def user_width(self) -> int:
        return self._user_width

    def __eq__(self, other):
        return (isinstance(other, AxiStreamSignature) and other.data_width == self.data_width
                and other.user_width == self.user_width)

    def __repr__(self):
        return (f"AxiStreamSignature(data_width={self.data_width}, "
                f"user_width={self.user_width})")
