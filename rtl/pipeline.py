"""The whole TTC pipeline as one stream stage: camera pixels in, a TTC code per pixel out."""

from __future__ import annotations

from dataclasses import dataclass

from amaranth.hdl import Cat, Module, Mux, unsigned
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out
from amaranth.utils import ceil_log2

from tauflow.model import fixed
from tauflow.model.config import Config
from tauflow.model.nodemem import QuantForest, node_word_bits

from .border_mask import BorderMask
from .divergence import Divergence
from .dog import DoG
from .downsample import Downsample
from .features import Features
from .forest import Forest
from .frame_sync import BankSwitch, FrameLatch, FrameValidity
from .framer import FrameError, Framer
from .gauss_first import GaussSplit, GridGabor, check_grid, stage_lanes
from .layouts import pixel_layout, result_layout
from .smooth import Smooth
from .streams import StreamRegister, queue
from .folded import spatial_stage
from .temporal_gabor import TemporalGabor
from .ttc_lut import TtcLut
from .tree_engine import node_depth

__all__ = ["Build", "BUILDS", "Pipeline"]


@dataclass(frozen=True)
class Target:
    """What a build is for: camera frames of ``width`` x ``height`` at ``fps``."""

    width: int = 320
    height: int = 240
    fps: float = 30.0

    def budget(self, clock_mhz: float) -> float:
        """Cycles per pixel the target allows at ``clock_mhz``."""
        return clock_mhz * 1e6 / (self.fps * self.width * self.height)


@dataclass(frozen=True)
class Build:
    """Build-time settings of the core: its parallelism and options.

    ``dog_mults``, ``temporal_mults``: multipliers of the DoG and temporal filter banks;
    ``spatial_cycles``, ``feature_cycles``: cycles per pixel asked of the spatial and
    feature stages (they size their banks); ``walkers``: forest walks per tree at once
    (x then y, or both); ``lanes``: pixels in the forest at once (node memories
    replicated, :class:`~.forest.Forest`); ``forest_banks``: 2 double-buffers the node
    memories (a new forest is written into the inactive bank while the video streams and
    committed at a frame boundary), 1 writes in place (only while no video streams);
    ``frame_store``: ``"onchip"`` (block RAM) or ``"ddr"`` (AXI4 master); ``ddr_slots``:
    chunks the DDR history keeps in flight (:class:`~.ddr_history.DdrHistory`'s
    ``slots``: more hide a longer memory latency, for ``nt * burst_pixels`` DoG words of
    buffer each, :meth:`~.ddr_history.DdrHistory.buffer_bits`);
    ``downsample``: 1, 2 or 4 (camera frames that much larger than the core's);
    ``debug``: results carry ``vx``, ``vy``, ``div_s`` too; ``clock_mhz``: the clock the
    constraints target; ``target``: the frame size and rate it is built for, whose
    cycle budget (:attr:`budget`) every stage's schedule must meet; ``stride`` and
    ``gauss_first``: the probe grid (``Config.stride``) and the fixed-point order
    (``Formats.gauss_first``) the build computes, applied to the configuration by
    :meth:`config` (1 and False leave it as it is).  Gauss first the spatial stage is
    :mod:`.gauss_first`'s, ``spatial_cycles`` per camera pixel sizing both its Gauss
    and its Gabor lanes, and ``feature_cycles`` and the forest count per grid point.
    """

    name: str = "default"
    dog_mults: int = 1
    temporal_mults: int = 2
    #: The folded stage (:mod:`.folded`, memory windows walked one element a cycle; in
    #: lanes below ``cfg.ns``), or ``spatial_form="parallel"`` (:mod:`.spatial_energy`,
    #: register windows, below ``cfg.ns`` only).
    spatial_cycles: int = 44
    spatial_form: str = "folded"
    feature_cycles: int = 60
    walkers: int = 1
    lanes: int = 1
    forest_banks: int = 2
    #: External memory by default: on chip, the history (``FrameHistory.memory_bits``) and
    #: the spatial line memories together outgrow an XC7Z045's block RAM at 320x240.
    frame_store: str = "ddr"
    ddr_slots: int = 2
    downsample: int = 1
    debug: bool = False
    clock_mhz: float = 150.0
    target: Target = Target()
    stride: int = 1
    gauss_first: bool = False

    def config(self, cfg: Config) -> Config:
        """``cfg`` with the build's probe grid and Gauss-first order."""
        if self.stride != 1:
            cfg = cfg.replace(stride=self.stride)
        if self.gauss_first:
            cfg = cfg.replace(fx=cfg.fx.replace(gauss_first=True))
        return cfg

    @property
    def budget(self) -> float:
        """Cycles per pixel the target allows at the build's clock."""
        return self.target.budget(self.clock_mhz)

    def replace(self, **changes) -> "Build":
        import dataclasses
        return dataclasses.replace(self, **changes)


#: The named builds: ``default`` for 320 x 240 at 30 fps at 150 MHz, ``fast`` for 640 x 480
#: at 60 fps at 200 MHz (every stage within the budget: the spatial stage in four folded
#: lanes, three pixels in the forest; its three node-memory copies per tree are not
#: double-buffered, to save block RAM), ``hd`` for 1280 x 720 at 30 fps at 200 MHz on
#: the stride-2 probe grid in the Gauss-first order (the spatial stage of
#: :mod:`.gauss_first`: its Gauss and Gabor lanes sized by ``spatial_cycles``; the
#: features and the forest at the grid points, a quarter of the pixels).  Both keep 4
#: chunks of the DDR history in flight (``ddr_slots``), to hide a longer memory latency
#: than 2 do (measured in the README, The hardware).
BUILDS = {
    "default": Build(),
    "fast": Build(name="fast", dog_mults=3, temporal_mults=14, spatial_cycles=11,
                  feature_cycles=9, walkers=2, lanes=3, forest_banks=1, clock_mhz=200.0,
                  target=Target(640, 480, 60.0), ddr_slots=4),
    "hd": Build(name="hd", dog_mults=5, temporal_mults=18, spatial_cycles=7,
                feature_cycles=28, walkers=2, lanes=1, forest_banks=2, clock_mhz=200.0,
                target=Target(1280, 720, 30.0), stride=2, gauss_first=True, ddr_slots=4),
}


class Pipeline(wiring.Component):
    """Camera pixels in, one result per pixel out, bit for bit the fixed-point model.

    :class:`~.framer.Framer` (every frame made ``width * factor`` x ``height * factor``)
    -> :class:`~.downsample.Downsample` (``factor``) -> :class:`~.dog.DoG` -> frame
    history and :class:`~.temporal_gabor.TemporalGabor` -> spatial energies
    (:func:`~.folded.spatial_stage`: :class:`~.folded.FoldedSpatialEnergy` or
    :class:`~.spatial_energy.SpatialEnergy`) -> :class:`~.features.Features` -> :class:`~.forest.Forest` -> border mask ->
    :class:`~.divergence.Divergence` -> :class:`~.smooth.Smooth` -> :class:`~.ttc_lut.TtcLut`.
    The border mask clears the validity of flow within ``cfg.margin`` of the frame edge
    (:func:`tauflow.model.pipeline.inside_mask`) and, at ``cfg.stride`` s > 1, passes
    the probe grid's beats only: the divergence, smoothing and table then work on
    frames of ``grid_size``.  Temporal first every stage before the mask computes every
    pixel.  Gauss first (``Formats.gauss_first``, ``Build.gauss_first``; stride 2):
    DoG -> :class:`~.gauss_first.GaussSplit` (each channel's Gauss at the grid lines) ->
    frame history and temporal filter (of those words) ->
    :class:`~.gauss_first.GridGabor` (the Gabor passes at the grid points) -> features,
    forest and border mask on the grid's beats only.

    Result ``k`` of frame ``n`` is the model's result (``FixedModel.run``) for the window
    of frames ``n - nt + 1 .. n`` at pixel (grid point) ``k``.  Frames ``0 .. nt - 2`` after reset have
    no whole window: their results are ``INVALID`` with ``valid`` low.  So are the
    results of every frame whose window holds a malformed input frame: when the framer
    finds input frame ``n`` malformed, every result that leaves from the next cycle on
    is invalid until output frame ``n + nt - 1`` has ended.  An error response of the
    DDR frame store (``m_axi``) counts alike, ``n`` the newest input frame begun: a
    faulty read word reaches only the frame being filtered, a failed write the next
    ``nt - 1`` frames, all at most ``n + nt - 1``.  (The pipeline is causal, so
    results that left earlier never saw the malformed pixels.)

    Cycles per pixel: the slowest stage's (``Build``); see ``make stages``.

    Parameters
    ----------
    cfg : Config
    qforest : QuantForest
        The forest in the node memories at configuration.
    cal : Calibration or None
        TTC calibration (moves the table's boundaries).
    width, height : int
        The core's frame size (after downsampling).
    build : Build

    Attributes
    ----------
    i : In(stream.Signature(pixel_layout(cfg)))
        Camera pixels with the camera's ``sof`` / ``eol``.
    o : Out(stream.Signature(result_layout(cfg, build.debug)))
        One result per pixel of the core's frame, raster order, framing regenerated.
    threshold : In(Features.threshold_shape(cfg))
        Energy threshold code (run time).  A new value takes effect with the first
        frame whose first pixel reaches the feature stage after the change (that stage
        sees a frame's first pixel about ``dog_size // 2 + ns // 2`` lines after the
        input does), never within a frame.
    wr_tree, wr_addr, wr_data, wr_en : In
        Node memory write port (:class:`~.forest.Forest`): with two banks it writes the
        inactive one, and only while ``forest_writable`` (else the word is dropped and
        ``forest_dropped`` pulses).
    forest_commit : In(1)
        One cycle: the bank written becomes active at the first pixel of the next frame
        that enters the forest stage (``forest_pending`` until then).
    forest_pending, forest_bank, forest_writable, forest_overrun, forest_dropped : Out(1)
        Commit waiting; the active bank; the inactive bank may be written; sticky: a
        walk was cut after ``max_depth + 1`` levels (a corrupt forest, leaf 0); a write
        was dropped this cycle.
    frame_error : Out(FrameError)
        The framer's report, one cycle per malformation.
    frame_in, frame_out : Out(1)
        One cycle when a frame's first pixel enters / its first result leaves.
    m_axi, ddr_error, ddr_read_error, ddr_write_error (``frame_store="ddr"`` only)
        The frame store's memory port (:class:`~.ddr_history.DdrHistory`); one cycle
        per error response: either kind, an erroneous read beat, a write response other
        than OKAY.
    """

    #: Submodules that are the Pipeline's own control logic, not stages.
    CONTROLLERS = ("thr_latch", "banks", "border", "validity")

    def __init__(self, *, cfg: Config, qforest: QuantForest, cal=None, width: int,
                 height: int, build: Build = BUILDS["default"]):
        if build.frame_store not in ("onchip", "ddr"):
            raise ValueError(f"frame_store must be 'onchip' or 'ddr', got {build.frame_store!r}")
        if cfg.fx.gauss_first:
            check_grid(cfg, width, height)
        self._cfg, self._qforest, self._cal = cfg, qforest, cal
        self._width, self._height, self._build = width, height, build
        f = build.downsample
        Downsample.check(width=width * f, height=height * f, factor=f)
        members = {
            "i": In(stream.Signature(pixel_layout(cfg))),
            "o": Out(stream.Signature(result_layout(cfg, build.debug))),
            "threshold": In(Features.threshold_shape(cfg),
                            init=fixed.energy_threshold_code(cfg)),
            "wr_tree": In(unsigned(max(1, ceil_log2(cfg.n_trees)))),
            "wr_addr": In(unsigned(ceil_log2(node_depth(cfg)))),
            "wr_data": In(unsigned(node_word_bits(cfg))),
            "wr_en": In(1),
            "forest_commit": In(1),
            "forest_pending": Out(1), "forest_bank": Out(1), "forest_writable": Out(1),
            "forest_overrun": Out(1), "forest_dropped": Out(1),
            "frame_error": Out(FrameError),
            "frame_in": Out(1),
            "frame_out": Out(1),
        }
        if build.frame_store == "ddr":
            from .ddr_history import DdrHistory
            self._ddr = DdrHistory(cfg=cfg, width=width, height=height, slots=build.ddr_slots)
            members["m_axi"] = Out(self._ddr.signature.members["m_axi"].signature)
            members["ddr_error"] = Out(1)
            members["ddr_read_error"] = Out(1)
            members["ddr_write_error"] = Out(1)
        super().__init__(members)

    @property
    def camera_size(self) -> tuple[int, int]:
        """Input frame size: the core's times the downsampling factor."""
        f = self._build.downsample
        return self._width * f, self._height * f

    @property
    def grid_size(self) -> tuple[int, int]:
        """Result frame size ``(width, height)``: the core's frame, or its probe grid
        (``ceil(width / s)`` x ``ceil(height / s)`` at ``cfg.stride`` s)."""
        gh, gw = self._cfg.grid_shape(self._height, self._width)
        return gw, gh

    @staticmethod
    def threshold_bits(cfg: Config) -> int:
        """Width of the energy threshold code."""
        return Features.threshold_shape(cfg).width

    @staticmethod
    def flow_fifo_depth(cfg: Config, width: int) -> int:
        """Debug results: a pixel's flow waits here while the divergence and the
        smoothing window look ``smooth // 2 + 2`` lines ahead of it (plus 64 beats of
        slack for the stages' own registers)."""
        return (cfg.smooth // 2 + 2) * width + 64

    @staticmethod
    def div_fifo_depth(cfg: Config) -> int:
        """Debug results: a pixel's smoothed divergence waits here for the TTC table's
        latency (plus 8 beats of slack for the result register)."""
        return TtcLut.latency(cfg) + 8

    def elaborate(self, platform):
        m = Module()
        cfg, b = self._cfg, self._build
        w, h = self._width, self._height
        cw, ch = self.camera_size

        m.submodules.framer = framer = Framer(cfg=cfg, width=cw, height=ch)
        m.submodules.downsample = down = Downsample(cfg=cfg, width=cw, height=ch,
                                                    factor=b.downsample)
        m.submodules.dog = dog = DoG(cfg=cfg, width=w, height=h, mults=b.dog_mults)
        gauss_first = cfg.fx.gauss_first
        front = dog.o
        if gauss_first:     # each channel's Gauss before the history (rtl/gauss_first.py)
            gl, sl = stage_lanes(cfg, w, b.spatial_cycles)
            m.submodules.gauss = gs = GaussSplit(cfg=cfg, width=w, height=h, x_lanes=gl,
                                                 y_lanes=gl)
            wiring.connect(m, dog.o, gs.i)
            front = gs.o
        ext = b.frame_store == "ddr"
        m.submodules.temporal = tg = TemporalGabor(cfg=cfg, width=w, height=h,
                                                   mults=b.temporal_mults,
                                                   history="external" if ext else "onchip")
        if gauss_first:
            m.submodules.spatial = sp = GridGabor(cfg=cfg, width=w, height=h, lanes=sl)
        else:
            m.submodules.spatial = sp = spatial_stage(cfg, b.spatial_cycles, b.spatial_form)(
                cfg=cfg, width=w, height=h, cycles=b.spatial_cycles)
        m.submodules.features = ft = Features(cfg=cfg, cycles=b.feature_cycles)
        m.submodules.forest = fo = Forest(cfg, self._qforest, walkers=b.walkers, lanes=b.lanes,
                                          banks=b.forest_banks)
        gw, gh = self.grid_size
        m.submodules.divergence = dv = Divergence(cfg=cfg, width=gw, height=gh)
        m.submodules.smooth = sm = Smooth(cfg=cfg, width=gw, height=gh)
        m.submodules.lut = lut = TtcLut(cfg=cfg, cal=self._cal)

        wiring.connect(m, wiring.flipped(self.i), framer.i)
        wiring.connect(m, framer.o, down.i)
        wiring.connect(m, down.o, dog.i)
        if ext:
            m.submodules.history = hist = self._ddr
            wiring.connect(m, front, hist.i)
            wiring.connect(m, hist.o, tg.i)
            wiring.connect(m, hist.m_axi, wiring.flipped(self.m_axi))
            m.d.comb += [self.ddr_error.eq(hist.error),
                         self.ddr_read_error.eq(hist.read_error),
                         self.ddr_write_error.eq(hist.write_error)]
        else:
            wiring.connect(m, front, tg.i)
        wiring.connect(m, tg.o, sp.i)
        # The feature stage keeps each beat on its input for its cycles per pixel; the
        # spatial stage holds while its output waits: without this register the two take
        # turns (their cycles per pixel add up).
        m.submodules.sp_reg = sp_reg = StreamRegister(sp.o.payload.shape())
        wiring.connect(m, sp.o, sp_reg.i)
        wiring.connect(m, sp_reg.o, ft.i)
        wiring.connect(m, ft.o, fo.i)
        m.submodules.thr_latch = thr = FrameLatch(Features.threshold_shape(cfg),
                                                  init=fixed.energy_threshold_code(cfg))
        m.d.comb += [thr.i.eq(self.threshold),
                     thr.sof_take.eq(ft.i.valid & ft.i.ready & ft.i.payload.sof),
                     ft.threshold.eq(thr.o)]
        m.d.comb += [fo.wr_tree.eq(self.wr_tree), fo.wr_addr.eq(self.wr_addr),
                     fo.wr_data.eq(self.wr_data), self.forest_overrun.eq(fo.overrun)]
        if b.forest_banks == 2:
            m.submodules.banks = sw = BankSwitch()
            m.d.comb += [sw.commit.eq(self.forest_commit), sw.wr_en.eq(self.wr_en),
                         sw.sof.eq(fo.i.payload.sof), sw.take.eq(fo.i.valid & fo.i.ready),
                         sw.bank_busy.eq(fo.bank_busy),
                         fo.bank.eq(sw.bank), fo.wr_bank.eq(sw.wr_bank), fo.wr_en.eq(sw.wr_en_o),
                         self.forest_dropped.eq(sw.dropped), self.forest_pending.eq(sw.pending),
                         self.forest_bank.eq(sw.active), self.forest_writable.eq(sw.writable)]
        else:
            m.d.comb += [fo.wr_en.eq(self.wr_en), self.forest_writable.eq(1)]

        m.submodules.border = border = BorderMask(cfg=cfg, width=w, height=h,
                                                  grid_input=gauss_first)
        wiring.connect(m, fo.o, border.i)
        flow = border.o
        # Debug: the flow waits in a FIFO for its pixel's result (fork here, join below).
        if b.debug:
            m.submodules.flow_fifo = ffifo = queue(2 * cfg.fx.flow.width,
                                                      self.flow_fifo_depth(cfg, gw))
            m.d.comb += [dv.i.valid.eq(flow.valid & ffifo.w_rdy),
                         ffifo.w_en.eq(flow.valid & dv.i.ready),
                         ffifo.w_data.eq(Cat(flow.payload.vx, flow.payload.vy)),
                         flow.ready.eq(dv.i.ready & ffifo.w_rdy)]
        else:
            m.d.comb += [dv.i.valid.eq(flow.valid), flow.ready.eq(dv.i.ready)]
        m.d.comb += dv.i.payload.eq(flow.payload)

        wiring.connect(m, dv.o, sm.i)
        if b.debug:
            m.submodules.div_fifo = dfifo = queue(cfg.fx.div.width, self.div_fifo_depth(cfg))
            m.d.comb += [lut.i.valid.eq(sm.o.valid & dfifo.w_rdy),
                         dfifo.w_en.eq(sm.o.valid & lut.i.ready),
                         dfifo.w_data.eq(sm.o.payload.div_s),
                         lut.i.payload.eq(sm.o.payload),
                         sm.o.ready.eq(lut.i.ready & dfifo.w_rdy)]
        else:
            wiring.connect(m, sm.o, lut.i)

        m.d.comb += [self.frame_error.eq(framer.error), self.frame_in.eq(framer.frame_start)]
        m.submodules.validity = fv = FrameValidity(nt=cfg.nt)
        free = ~self.o.valid | self.o.ready
        res = lut.o.payload
        if b.debug:
            join = lut.o.valid & ffifo.r_rdy & dfifo.r_rdy
            m.d.comb += [lut.o.ready.eq(free & ffifo.r_rdy & dfifo.r_rdy),
                         ffifo.r_en.eq(free & join), dfifo.r_en.eq(free & join)]
        else:
            join = lut.o.valid
            m.d.comb += lut.o.ready.eq(free)
        # A bus error of the frame store counts as a malformation of the newest frame: its
        # faulty words reach at most the frames up to that frame's + nt - 1.
        bus_error = hist.error if ext else 0
        m.d.comb += [fv.frame_start.eq(framer.frame_start),
                     fv.error.eq((framer.error.as_value() != 0) | bus_error),
                     fv.sof.eq(res.sof), fv.take.eq(free & join)]
        with m.If(self.o.valid & self.o.ready):
            m.d.sync += self.o.valid.eq(0)
        m.d.sync += self.frame_out.eq(0)
        with m.If(free & join):
            code = Mux(fv.bad, fixed.INVALID(cfg), res.ttc)
            m.d.sync += [self.o.valid.eq(1), self.o.payload.ttc.eq(code),
                         self.o.payload.valid.eq(code != fixed.INVALID(cfg)),
                         self.o.payload.sof.eq(res.sof), self.o.payload.eol.eq(res.eol)]
            if b.debug:
                fw = cfg.fx.flow.width
                m.d.sync += [self.o.payload.vx.eq(ffifo.r_data[:fw]),
                             self.o.payload.vy.eq(ffifo.r_data[fw:]),
                             self.o.payload.div_s.eq(dfifo.r_data)]
            with m.If(res.sof):
                m.d.sync += self.frame_out.eq(1)
        return m

