"""The tauflow IP core: AXI4-Stream video in, AXI4-Stream TTC out, AXI4-Lite control."""

from __future__ import annotations

from amaranth.hdl import Cat, Const, Module, Signal, signed, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from tauflow.model import fixed
from tauflow.model.config import Config
from tauflow.model.nodemem import QuantForest, node_word_bits

from .axi_lite import AxiLiteSignature, Reg, Registers
from .axis import AxiStreamSignature
from .pipeline import BUILDS, Build, Pipeline

__all__ = ["Core", "ID", "VERSION", "registers", "out_layout", "out_bytes"]

#: ``ID`` register: ASCII "TauF".
ID = 0x54617546
#: ``VERSION`` register: major << 16 | minor.
VERSION = (0 << 16) | 1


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
    """The AXI4-Lite register map (byte offsets); ``make verilog`` writes it out."""
    thr = Pipeline.threshold_bits(cfg)
    word = node_word_bits(cfg)
    code = fixed.energy_threshold_code(cfg)
    return [
        Reg("ID", 0x00, "ro", 32, doc='ASCII "TauF" (0x54617546)'),
        Reg("VERSION", 0x04, "ro", 32, doc="major << 16 | minor"),
        Reg("FRAME_SIZE", 0x08, "ro", 32, doc="core frame: width | height << 16"),
        Reg("BUILD", 0x0C, "ro", 32,
            doc="nt | n_trees << 8 | downsample << 16 | ddr << 20 | debug << 21 | "
                "ttc code bits << 24"),
        Reg("THRESHOLD_LO", 0x10, "rw", 32, init=code & 0xFFFF_FFFF,
            doc=f"energy threshold code, bits 31..0 (unsigned, {thr} bits, the totals' "
                "format); change between frames"),
        Reg("THRESHOLD_HI", 0x14, "rw", max(1, thr - 32), init=code >> 32,
            doc="energy threshold code, bits above 31"),
        Reg("STATUS", 0x18, "w1c", 6,
            doc="sticky: short line | long line << 1 | early sof << 2 | stray pixels << 3"
                " | frame-store bus error << 4 | forest write dropped << 5; write 1 to clear"),
        Reg("FRAMES_IN", 0x1C, "ro", 32, doc="frames begun at the input since reset"),
        Reg("FRAMES_OUT", 0x20, "ro", 32, doc="frames begun at the output since reset"),
        Reg("MALFORMED", 0x24, "ro", 32, doc="malformations found since reset"),
        Reg("FOREST_ADDR", 0x28, "rw", 32,
            doc="node memory write address: node | tree << 16"),
        Reg("FOREST_DATA_LO", 0x2C, "rw", 32, doc="node word bits 31..0"),
        Reg("FOREST_DATA_HI", 0x30, "wo", max(1, word - 32),
            doc=f"node word bits {word - 1}..32; writing it writes the {word}-bit word "
                + ("into the inactive bank if FOREST_STATUS.writable, else drops it "
                   "(STATUS bit 5)" if build.forest_banks == 2
                   else "(write only while no video streams)")),
        Reg("FOREST_CTRL", 0x34, "wo", 1,
            doc="write 1: commit; the inactive bank (the forest written) becomes active at "
                "the first pixel of the next frame (FOREST_STATUS.pending until then)"),
        Reg("FOREST_STATUS", 0x38, "ro", 4,
            doc="commit pending | active bank << 1 | writable << 2 | overrun << 3 (sticky "
                "until reset: a walk cut after max_depth + 1 levels, corrupt forest, leaf 0)"),
    ]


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
        Results (:func:`out_layout`), one beat per pixel of the core's frame, raster
        order, ``tuser[0]`` on the first, ``tlast`` at the end of each line.
    s_axil : In(AxiLiteSignature(addr_width=8))
        Control and status (:func:`registers`); unmapped addresses answer SLVERR.
    m_axi : Out(Axi4Signature), only with ``frame_store="ddr"``
        The frame history in external memory (:class:`~.ddr_history.DdrHistory`).
    """

    @classmethod
    def from_forest(cls, forest, *, width: int, height: int,
                    build: Build = BUILDS["default"], cfg: Config | None = None,
                    pipeline=Pipeline) -> "Core":
        """The core for a forest: a :class:`~tauflow.model.forest.Forest`, or the path of
        a forest file (``Forest.save``'s ``.npz``), quantised and calibrated exactly as
        the fixed-point model does it.  ``cfg`` defaults to the forest's configuration.
        The model is kept as ``core.model``: the specification the core is tested
        against.  ``make verilog``, ``make report``, ``make formal`` and the tests all
        build their cores here."""
        from tauflow.model.fixed import FixedModel
        from tauflow.model.forest import Forest
        if not isinstance(forest, Forest):
            forest = Forest.load(forest)
        cfg = forest.config if cfg is None else cfg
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
        self._regs = Registers(registers(cfg, build, width, height), addr_width=8)
        members = {
            "s_axis": In(AxiStreamSignature(data_width=8)),
            "m_axis": Out(AxiStreamSignature(data_width=8 * out_bytes(cfg, build.debug))),
            "s_axil": In(AxiLiteSignature(addr_width=8)),
        }
        if build.frame_store == "ddr":
            members["m_axi"] = Out(self._pipe.signature.members["m_axi"].signature)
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

        # Read-only information.
        m.d.comb += [
            r.ID.eq(ID), r.VERSION.eq(VERSION),
            r.FRAME_SIZE.eq(self._width | (self._height << 16)),
            r.BUILD.eq(cfg.nt | (cfg.n_trees << 8) | (b.downsample << 16)
                       | (int(b.frame_store == "ddr") << 20) | (int(b.debug) << 21)
                       | (cfg.fx.ttc_code_bits << 24)),
        ]
        # Status.
        frames_in, frames_out, malformed = Signal(32), Signal(32), Signal(32)
        with m.If(p.frame_in):
            m.d.sync += frames_in.eq(frames_in + 1)
        with m.If(p.frame_out):
            m.d.sync += frames_out.eq(frames_out + 1)
        err = p.frame_error.as_value()
        with m.If(err != 0):
            m.d.sync += malformed.eq(malformed + 1)
        ddr_err = p.ddr_error if b.frame_store == "ddr" else Const(0, 1)
        m.d.comb += [r.FRAMES_IN.eq(frames_in), r.FRAMES_OUT.eq(frames_out),
                     r.MALFORMED.eq(malformed),
                     r.STATUS_set.eq(Cat(err, ddr_err, p.forest_dropped)),
                     r.FOREST_STATUS.eq(Cat(p.forest_pending, p.forest_bank,
                                            p.forest_writable, p.forest_overrun))]
        # Run-time settings.
        m.d.comb += [
            p.threshold.eq(Cat(r.THRESHOLD_LO, r.THRESHOLD_HI)),
            p.wr_addr.eq(r.FOREST_ADDR[:16]), p.wr_tree.eq(r.FOREST_ADDR[16:]),
            p.wr_data.eq(Cat(r.FOREST_DATA_LO, r.FOREST_DATA_HI)),
            p.wr_en.eq(r.FOREST_DATA_HI_we),
            p.forest_commit.eq(r.FOREST_CTRL_we & r.FOREST_CTRL[0]),
        ]
        return m
