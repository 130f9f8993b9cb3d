"""The tauflow IP core: AXI4-Stream video in, AXI4-Stream TTC out, AXI4-Lite control."""

from __future__ import annotations

from amaranth.hdl import Cat, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from tauflow.model.config import Config
from tauflow.model.nodemem import QuantForest

from .axi_lite import AxiLiteSignature, Reg, Registers
from .axis import AxiStreamSignature
from .framer import FrameError
from .pipeline import BUILDS, Build, Pipeline
from .regmap import ADDR_WIDTH, ID, VERSION, core_map

__all__ = ["Core", "ID", "VERSION", "registers", "out_layout", "out_bytes"]


def _bytes(width: int) -> int:
    return 8 * -(-width // 8)


def out_layout(cfg: Config, debug: bool) -> data.StructLayout:
    """``m_axis`` ``tdata``: byte 0 the TTC code (bits 0..5 at the default code width) and
    ``valid`` (bit 7); with ``debug`` then ``vx``, ``vy`` (``cfg.fx.flow``, sign-extended
    to whole bytes) and ``div_s`` (``cfg.fx.div``, sign-extended)."""
    code = cfg.fx.ttc_code_bits
    if code > 7:
        raise ValueError("the TTC code must fit 7 bits of byte 0")
    fields = {"ttc": unsigned(code), "pad": unsigned(7 - code), "valid": 1}
    if debug:
        fl, dv = cfg.fx.flow, cfg.fx.div
        fields |= {"vx": signed(_bytes(fl.width)), "vy": signed(_bytes(fl.width)),
                   "div_s": signed(_bytes(dv.width))}
    return data.StructLayout(fields)


def out_bytes(cfg: Config, debug: bool) -> int:
    return out_layout(cfg, debug).size // 8


def registers(cfg: Config, build: Build, width: int, height: int) -> list[Reg]:
    """The AXI4-Lite register table of the core's register block: that of the register
    description :func:`~.regmap.core_map` (which depends on ``cfg`` only)."""
    return core_map(cfg).regs()


class Core(wiring.Component):
    """The TTC core as an FPGA design instantiates it.

    One clock (``clk``), synchronous active-high reset (``rst``), all parameters from the
    configuration object and the :class:`~.pipeline.Build`.  The datapath is the
    :class:`~.pipeline.Pipeline`; this adds the AXI interfaces and the status counters.

    Parameters
    ----------
    cfg : Config
    qforest : QuantForest
    cal : Calibration or None
    width, height : int
        The core's frame size (the camera's is ``downsample`` times larger).
    build : Build
    pipeline : the datapath class, :class:`~.pipeline.Pipeline` (the formal checks give
        mutants of it)

    Attributes
    ----------
    s_axis : In(AxiStreamSignature(data_width=8))
        Video in: ``tdata`` an 8-bit gray pixel, ``tuser[0]`` start of frame on the first
        pixel, ``tlast`` end of line.
    m_axis : Out(AxiStreamSignature(data_width=8 * out_bytes(cfg, debug)))
        Results (:func:`out_layout`), one beat per pixel of the core's frame (per
        probe-grid point at ``cfg.stride`` > 1: ``Pipeline.grid_size``), raster order,
        ``tuser[0]`` on the first, ``tlast`` at the end of each line.
    s_axil : In(AxiLiteSignature(addr_width=8))
        Control and status (the register description :func:`~.regmap.core_map`);
        unmapped addresses answer SLVERR.
    m_axi : Out(Axi4Signature), only with ``frame_store="ddr"``
        The frame history in external memory (:class:`~.ddr_history.DdrHistory`).
    irq : Out(1)
        Interrupt, level, active high: high from the cycle after a cause of
        ``IRQ_PENDING`` is set while enabled in ``IRQ_ENABLE`` until it is cleared or
        disabled (:data:`~.regmap.IRQ_CAUSES`).
    """

    @classmethod
    def from_forest(cls, forest, *, width: int, height: int,
                    build: Build = BUILDS["default"], cfg: Config | None = None,
                    pipeline=Pipeline) -> "Core":
        """The core for a forest: a :class:`~tauflow.model.forest.Forest`, or the path of
        a forest file (``Forest.save``'s ``.npz``), quantised and calibrated exactly as
        the fixed-point model does it.  ``cfg`` defaults to the forest's configuration;
        the build's probe grid and order apply to it (:meth:`~.pipeline.Build.config`).
        The model is kept as ``core.model``: the specification the core is tested
        against.  ``make verilog``, ``make report``, ``make formal`` and the tests all
        build their cores here."""
        from tauflow.model.fixed import FixedModel
        from tauflow.model.forest import Forest
        if not isinstance(forest, Forest):
            forest = Forest.load(forest)
        cfg = build.config(forest.config if cfg is None else cfg)
        model = FixedModel(cfg, forest)
        core = cls(cfg=cfg, qforest=model.qforest, cal=model.cal, width=width,
                   height=height, build=build, pipeline=pipeline)
        core.model = model
        return core

    def __init__(self, *, cfg: Config, qforest: QuantForest, cal=None, width: int,
                 height: int, build: Build = BUILDS["default"], pipeline=Pipeline):
        self._cfg, self._build = cfg, build
        self._width, self._height = width, height
        self._pipe = pipeline(cfg=cfg, qforest=qforest, cal=cal, width=width, height=height,
                              build=build)
        self._map = core_map(cfg)
        self._regs = Registers(self._map.regs(), addr_width=ADDR_WIDTH)
        members = {
            "s_axis": In(AxiStreamSignature(data_width=8)),
            "m_axis": Out(AxiStreamSignature(data_width=8 * out_bytes(cfg, build.debug))),
            "s_axil": In(AxiLiteSignature(addr_width=ADDR_WIDTH)),
        }
        if build.frame_store == "ddr":
            members["m_axi"] = Out(self._pipe.signature.members["m_axi"].signature)
        members["irq"] = Out(1)
        super().__init__(members)

    def elaborate(self, platform):
        m = Module()
        cfg, b = self._cfg, self._build
        m.submodules.pipeline = p = self._pipe
        m.submodules.regs = r = self._regs

        wiring.connect(m, wiring.flipped(self.s_axil), r.bus)
        m.d.comb += [
            p.i.valid.eq(self.s_axis.tvalid), self.s_axis.tready.eq(p.i.ready),
            p.i.payload.pixel.eq(self.s_axis.tdata), p.i.payload.sof.eq(self.s_axis.tuser[0]),
            p.i.payload.eol.eq(self.s_axis.tlast),
        ]
        out = Signal(out_layout(cfg, b.debug))
        res = p.o.payload
        m.d.comb += [out.ttc.eq(res.ttc), out.valid.eq(res.valid)]
        if b.debug:
            m.d.comb += [out.vx.eq(res.vx), out.vy.eq(res.vy), out.div_s.eq(res.div_s)]
        m.d.comb += [
            self.m_axis.tvalid.eq(p.o.valid), p.o.ready.eq(self.m_axis.tready),
            self.m_axis.tdata.eq(out), self.m_axis.tuser.eq(res.sof),
            self.m_axis.tlast.eq(res.eol),
        ]
        if b.frame_store == "ddr":
            wiring.connect(m, p.m_axi, wiring.flipped(self.m_axi))

        # Every register word through its fields (the register description).
        reg = {d.name: data.View(d.layout(), getattr(r, d.name if d.access != "w1c"
                                                    else f"{d.name}_set"))
               for d in self._map}
        # Read-only information.
        major, minor = VERSION
        m.d.comb += [
            reg["ID"].id.eq(ID), reg["VERSION"].major.eq(major),
            reg["VERSION"].minor.eq(minor),
            reg["FRAME_SIZE"].width.eq(self._width), reg["FRAME_SIZE"].height.eq(self._height),
            reg["BUILD"].nt.eq(cfg.nt), reg["BUILD"].n_trees.eq(cfg.n_trees),
            reg["BUILD"].downsample.eq(b.downsample),
            reg["BUILD"].ddr.eq(int(b.frame_store == "ddr")),
            reg["BUILD"].debug.eq(int(b.debug)),
            reg["BUILD"].ttc_code_bits.eq(cfg.fx.ttc_code_bits),
        ]
        # Status.
        frames_in, frames_out, malformed = Signal(32), Signal(32), Signal(32)
        with m.If(p.frame_in):
            m.d.sync += frames_in.eq(frames_in + 1)
        with m.If(p.frame_out):
            m.d.sync += frames_out.eq(frames_out + 1)
        err = p.frame_error
        with m.If(err.as_value() != 0):
            m.d.sync += malformed.eq(malformed + 1)
        status = reg["STATUS"]
        for e in FrameError:
            m.d.comb += status[e.name.lower()].eq((err.as_value() & e.value) != 0)
        if b.frame_store == "ddr":
            m.d.comb += status.bus_error.eq(p.ddr_error)
            # Both kinds in one cycle count two; the count stops at its top.
            bus_errors, nxt = Signal(32), Signal(33)
            m.d.comb += [nxt.eq(bus_errors + p.ddr_read_error + p.ddr_write_error),
                         reg["BUS_ERRORS"].count.eq(bus_errors)]
            m.d.sync += bus_errors.eq(Mux(nxt[32], (1 << 32) - 1, nxt[:32]))
        fs = reg["FOREST_STATUS"]
        m.d.comb += [reg["FRAMES_IN"].count.eq(frames_in),
                     reg["FRAMES_OUT"].count.eq(frames_out),
                     reg["MALFORMED"].count.eq(malformed),
                     status.forest_dropped.eq(p.forest_dropped),
                     fs.pending.eq(p.forest_pending), fs.bank.eq(p.forest_bank),
                     fs.writable.eq(p.forest_writable), fs.overrun.eq(p.forest_overrun)]
        # Interrupt causes: one cycle each (the commit at its edge).
        # (result lines: the probe grid's at a stride, Pipeline.grid_size)
        lines = p.grid_size[1]
        out_line = Signal(range(lines))
        frame_done = Signal()
        with m.If(self.m_axis.tvalid & self.m_axis.tready & self.m_axis.tlast):
            m.d.sync += out_line.eq(Mux(out_line == lines - 1, 0, out_line + 1))
            m.d.comb += frame_done.eq(out_line == lines - 1)
        was_pending = Signal()
        m.d.sync += was_pending.eq(p.forest_pending)
        irq_set = reg["IRQ_PENDING"]
        m.d.comb += [irq_set.frame_done.eq(frame_done),
                     irq_set.malformed.eq(err.as_value() != 0),
                     irq_set.bus_error.eq(status.bus_error),
                     irq_set.forest_committed.eq(was_pending & ~p.forest_pending)]
        m.d.sync += self.irq.eq((r.IRQ_PENDING & r.IRQ_ENABLE).any())
        # Run-time settings.
        m.d.comb += [
            p.threshold.eq(Cat(reg["THRESHOLD_LO"].code, reg["THRESHOLD_HI"].code)),
            p.wr_addr.eq(reg["FOREST_ADDR"].node), p.wr_tree.eq(reg["FOREST_ADDR"].tree),
            p.wr_data.eq(Cat(reg["FOREST_DATA_LO"].bits, reg["FOREST_DATA_HI"].bits)),
            p.wr_en.eq(r.FOREST_DATA_HI_we),
            p.forest_commit.eq(r.FOREST_CTRL_we & reg["FOREST_CTRL"].commit),
        ]
        return m
