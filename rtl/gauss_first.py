"""The spatial stage in the Gauss-first order on a probe grid
(:attr:`~tauflow.model.config.Formats.gauss_first`, ``Config.stride`` 2): each channel's
Gauss on the DoG frame before the frame history, its Gabor pass after the temporal
filter, every filter computing only the outputs the grid needs.

Two components around the history and the temporal filter:

* :class:`GaussSplit` (DoG frame in): the vertical channel's Gauss along ``x`` at the
  grid columns of every row, the horizontal channel's Gauss along ``y`` at every column
  of the grid rows (:func:`tauflow.model.fixed.gauss_dog`), merged into one stream of
  history words in the fixed order of :func:`combined_order`;
* :class:`GridGabor` (the temporal outputs of those words in): the order's words split
  back into the channels, the horizontal channel's Gabor along ``x`` and the vertical
  channel's along ``y``, both at the grid points only, joined into one energy beat per
  grid point (:func:`tauflow.model.fixed.gauss_first_energy`).

At stride 2 the combined frame of a ``width`` x ``height`` DoG frame has ``width *
height`` words (half of every row's Gauss outputs along ``x``, every column's on half
the rows along ``y``), so the frame history and the temporal filter take it as a frame
of that size, unchanged.  The horizontal channel's line memory holds DoG-rate words
(``ns`` lines of one word a column) and the vertical channel's Gabor line memory the
grid columns only: the memory a wide frame needs (README, "Gauss first").
"""

from __future__ import annotations

import math

import numpy as np
from amaranth.hdl import Module, Mux, Signal
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from tauflow.model.config import Config

from . import streams
from .folded import LanedFilter, combine_period
from .layouts import dog_layout, element_layout, energy_layout, shape_of, temporal_layout
from .spatial_energy import _signals, join_channels

__all__ = ["combined_order", "check_grid", "grid_lanes", "stage_lanes", "GaussSplit", "GridGabor"]

#: Words of the combined order: a vertical channel word (Gauss along x), a horizontal one.
V, H = 0, 1


def check_grid(cfg: Config, width: int, height: int) -> None:
    """The Gauss-first grid stage's rules: ``Formats.gauss_first``, stride 2, an even
    frame, and a Gauss word in the DoG word's format (the history stores it)."""
    if not cfg.fx.gauss_first or cfg.stride != 2:
        raise ValueError("the Gauss-first grid stage needs Formats.gauss_first and stride 2")
    if width % 2 or height % 2:
        raise ValueError(f"the Gauss-first grid stage needs an even frame, not {width}x{height}")
    if cfg.fx.gauss_dog != cfg.fx.dog:
        raise ValueError("the history stores the Gauss words as DoG words: gauss_dog must "
                         f"be the DoG format {cfg.fx.dog}, not {cfg.fx.gauss_dog}")


def grid_lanes(cfg: Config, width: int, need: int) -> int:
    """The fewest lanes, at least ``need``, that a ``width``-wide grid filter along ``x``
    can have (:class:`~.folded.LanedFilter`: ``width`` a multiple of ``s lanes`` and at
    least twice it, ``s lanes < ns - 1``); they also split the grid columns evenly."""
    s = cfg.stride
    for n in range(max(1, need), width // (2 * s) + 1):
        if width % (n * s) == 0 and (n * s < cfg.ns - 1 or n == 1):
            return n
    raise ValueError(f"no lane count from {need} fits a {width}-wide grid filter "
                     f"(stride {s}, ns {cfg.ns})")


def stage_lanes(cfg: Config, width: int, cycles: float) -> tuple[int, int]:
    """``(Gauss lanes, Gabor lanes)`` of the grid stage for ``cycles`` per camera pixel
    (``Build.spatial_cycles``): :class:`GaussSplit`'s ``ns / (s lanes)`` and
    :class:`GridGabor`'s ``period / (s^2 lanes)`` within it, by :func:`grid_lanes`."""
    s = cfg.stride
    gauss = grid_lanes(cfg, width, math.ceil(cfg.ns / (s * cycles)))
    gabor = grid_lanes(cfg, width, math.ceil(GridGabor.period_of(cfg=cfg) / (s * s * cycles)))
    return gauss, gabor


def combined_order(cfg: Config, width: int, height: int) -> np.ndarray:
    """``(channel, y, x)`` of each word of a combined frame, in stream order: for each
    row ``k``, the vertical channel's words of row ``k`` (its grid columns ``0, s, ..``),
    then, when row ``k - r`` (``r = ns // 2``) is a grid row, the horizontal channel's
    words of row ``k - r`` (every column); after the last row, the horizontal channel's
    remaining grid rows.  The horizontal channel's row ``k - r`` is the first that row
    ``k`` of the DoG completes, so each channel's words leave about when the DoG has
    them."""
    s, r = cfg.stride, cfg.ns // 2
    cols, xs = np.arange(0, width, s), np.arange(width)
    out = []

    def vrow(k):
        out.append(np.stack([np.full(cols.size, V), np.full(cols.size, k), cols], 1))

    def hrow(t):
        out.append(np.stack([np.full(width, H), np.full(width, t), xs], 1))

    for k in range(height):
        vrow(k)
        if k - r >= 0 and (k - r) % s == 0:
            hrow(k - r)
    for t in range(max(0, height - r), height):
        if t % s == 0:
            hrow(t)
    return np.concatenate(out)


class _Order:
    """The position in :func:`combined_order` of the next word, as counters: ``part`` is
    :data:`H` while the horizontal channel's words of row ``k - r`` (or, in the tail, of
    a remaining grid row) are due, else :data:`V`.  :meth:`step` advances by one word."""

    def __init__(self, m: Module, cfg: Config, width: int, height: int, name: str):
        s, r = cfg.stride, cfg.ns // 2
        self._m, self._w, self._h, self._s, self._r = m, width, height, s, r
        self.k = Signal(range(height + r + 1), name=f"{name}_k")   # row (tail: past H - 1)
        self.part = Signal(name=f"{name}_part")
        self.x = Signal(range(width), name=f"{name}_x")
        self.first = Signal(name=f"{name}_first")
        m.d.comb += self.first.eq((self.k == 0) & (self.part == V) & (self.x == 0))

    def _h_row(self, k):
        """Row ``k`` of the walk has horizontal words: ``k - r`` a grid row inside the
        frame."""
        s, r, h = self._s, self._r, self._h
        t = k - r
        return (k >= r) & (t < h) & (t[:max(1, (s - 1).bit_length())] == 0) if s > 1 else \
            (k >= r) & (t < h)

    def step(self, en) -> None:
        m, w, s, h = self._m, self._w, self._s, self._h
        k, part, x = self.k, self.part, self.x
        last = self._last()
        # next row of the walk: the next k with vertical words (k < h) or horizontal ones
        nk = Signal.like(k, name=f"{k.name}_next")
        m.d.comb += nk.eq(k + 1)
        tail_next = Signal.like(k, name=f"{k.name}_tail")
        # in the tail (k >= h) only grid rows' horizontal words: skip to the next one,
        # one or two rows on at stride 2 (check_grid)
        m.d.comb += tail_next.eq(Mux(self._h_row(k + 1), k + 1, k + 2))
        with m.If(en):
            with m.If(part == V):
                with m.If(x >= w - s):
                    m.d.sync += x.eq(0)
                    with m.If(self._h_row(k)):
                        m.d.sync += part.eq(H)
                    with m.Elif(k + 1 < h):
                        m.d.sync += k.eq(nk)
                    with m.Else():       # the last row had no horizontal words: the tail
                        m.d.sync += k.eq(tail_next)
                        m.d.sync += part.eq(H)
                with m.Else():
                    m.d.sync += x.eq(x + s)
            with m.Else():
                with m.If(x == w - 1):
                    m.d.sync += x.eq(0)
                    with m.If(last):
                        m.d.sync += [k.eq(0), part.eq(V)]
                    with m.Elif(k + 1 < h):
                        m.d.sync += [k.eq(nk), part.eq(V)]
                    with m.Else():
                        m.d.sync += k.eq(tail_next)
                with m.Else():
                    m.d.sync += x.eq(x + 1)

    def _last(self):
        """The horizontal row being walked is the frame's last grid row."""
        s, r, h = self._s, self._r, self._h
        last_grid = (h - 1) // s * s
        return self.k == last_grid + r


class GaussSplit(wiring.Component):
    """Both channels' Gauss of the DoG frame (``Formats.gauss_first``), bit for bit
    :func:`tauflow.model.fixed.gauss_dog`: the vertical channel's along ``x`` at the
    grid columns (:class:`~.folded.LanedFilter`, ``x_lanes`` lanes), the horizontal
    channel's along ``y`` on the grid rows (``y_lanes`` lanes, a line memory of ``ns``
    DoG lines split between them); a fork in front (the beat moves when both have it), a
    queue of one row of words behind each (a filter holds while its output waits: so
    both work while the other's words leave; :class:`~.streams.RegisteredQueue`, its
    block RAM reads registered), and the merge into :func:`combined_order`.

    Cycles per pixel: the slower filter's, ``ns / (2 x_lanes)`` along ``x`` and ``ns /
    (2 y_lanes)`` along ``y`` (:meth:`cycles_per_pixel`), at least 1.  One multiplier a
    lane.

    Attributes
    ----------
    i : In(stream.Signature(dog_layout(cfg)))
        DoG codes, raster order, ``width`` x ``height`` frames.
    o : Out(stream.Signature(dog_layout(cfg)))
        The Gauss words (``cfg.fx.gauss_dog``, the DoG's format) in
        :func:`combined_order`, framed as a ``width`` x ``height`` frame.
    """

    def __init__(self, *, cfg: Config, width: int, height: int, x_lanes: int = 1,
                 y_lanes: int = 1):
        check_grid(cfg, width, height)
        # every rule before any lane is built (a half-built stage leaves lanes unused)
        LanedFilter.check(cfg, axis="x", width=width, height=height, lanes=x_lanes,
                          grid=cfg.stride)
        LanedFilter.check(cfg, axis="y", width=width, height=height, lanes=y_lanes,
                          grid=cfg.stride)
        self._cfg, self._w, self._h = cfg, width, height
        self._xl, self._yl = x_lanes, y_lanes
        code = shape_of(cfg.fx.dog)
        self._gx = LanedFilter(cfg=cfg, axis="x", kind="gauss", code=code, width=width,
                               height=height, period=cfg.ns, lanes=x_lanes, grid=cfg.stride,
                               nsig=1, word="gauss_dog")
        self._gy = LanedFilter(cfg=cfg, axis="y", kind="gauss", code=code, width=width,
                               height=height, period=cfg.ns, lanes=y_lanes, grid=cfg.stride,
                               nsig=1, word="gauss_dog")
        super().__init__({"i": In(stream.Signature(dog_layout(cfg))),
                          "o": Out(stream.Signature(dog_layout(cfg)))})

    @staticmethod
    def cycles_per_pixel(*, cfg: Config, x_lanes: int, y_lanes: int) -> float:
        s = cfg.stride
        return max(1.0, cfg.ns / (s * x_lanes), cfg.ns / (s * y_lanes))

    @staticmethod
    def memory_bits(*, cfg: Config, width: int, x_lanes: int) -> int:
        """The line memory (``ns`` DoG lines) and the ``x`` lanes' row windows."""
        return (cfg.ns * width + x_lanes * LanedFilter.x_depth(cfg, x_lanes, cfg.stride)
                ) * cfg.fx.dog.width

    def elaborate(self, platform):
        m = Module()
        cfg, w, h = self._cfg, self._w, self._h
        m.submodules.gx = gx = self._gx
        m.submodules.gy = gy = self._gy
        code = shape_of(cfg.fx.dog)
        elem = element_layout(data.ArrayLayout(code, 1))
        # A filter holds its whole datapath, input side too, while its output waits, so
        # each has a queue: one row of vertical words while horizontal ones leave, one
        # row of horizontal words while the vertical words of the rows that complete
        # them leave (and the lanes' slack).
        m.submodules.vq = vq = streams.queue(elem, w // cfg.stride + 8, registered=True)
        m.submodules.hq = hq = streams.queue(elem, w + 8, registered=True)
        src = Signal(elem)
        m.d.comb += [src.data[0].eq(self.i.payload.dog), src.sof.eq(self.i.payload.sof),
                     src.eol.eq(self.i.payload.eol),
                     gx.i.payload.eq(src), gy.i.payload.eq(src)]
        streams.fork(m, self.i.valid, self.i.ready, [(gx.i.valid, gx.i.ready),
                                                     (gy.i.valid, gy.i.ready)])
        m.d.comb += [vq.w_data.eq(gx.o.payload.as_value()), vq.w_en.eq(gx.o.valid),
                     gx.o.ready.eq(vq.w_rdy)]
        m.d.comb += [hq.w_data.eq(gy.o.payload.as_value()), hq.w_en.eq(gy.o.valid),
                     gy.o.ready.eq(hq.w_rdy)]
        vword, hword = data.View(elem, vq.r_data), data.View(elem, hq.r_data)

        order = _Order(m, cfg, w, h, "mo")
        ox = Signal(range(w), name="out_x")
        take_v = (order.part == V) & vq.r_rdy
        take_h = (order.part == H) & hq.r_rdy
        free = ~self.o.valid | self.o.ready
        go = free & (take_v | take_h)
        m.d.comb += [vq.r_en.eq(free & (order.part == V)),
                     hq.r_en.eq(free & (order.part == H))]
        order.step(go)
        with m.If(self.o.valid & self.o.ready):
            m.d.sync += self.o.valid.eq(0)
        with m.If(go):
            m.d.sync += [self.o.valid.eq(1),
                         self.o.payload.dog.eq(Mux(order.part == V, vword.data[0],
                                                   hword.data[0])),
                         self.o.payload.sof.eq(order.first),
                         self.o.payload.eol.eq(ox == w - 1),
                         ox.eq(Mux(ox == w - 1, 0, ox + 1))]
        return m


class GridGabor(wiring.Component):
    """The Gabor passes of both channels at the grid points, from the temporal outputs
    of :class:`GaussSplit`'s words (in :func:`combined_order`, framed as a ``width`` x
    ``height`` frame), bit for bit :func:`tauflow.model.fixed.gauss_first_energy`: the
    words split by the order (the vertical channel's to a ``width / 2`` x ``height``
    frame, the horizontal channel's to a ``width`` x ``height / 2`` one; each through
    a queue of one row, :class:`~.streams.RegisteredQueue`, see :meth:`elaborate`), the
    horizontal channel's
    Gabor along ``x`` at the grid columns and the vertical channel's along ``y`` at the
    grid rows (:class:`~.folded.LanedFilter`, ``lanes`` each), joined.

    Cycles per camera pixel: each filter's period over ``4 lanes``
    (:meth:`cycles_per_pixel`; the two run side by side).

    Attributes
    ----------
    i : In(stream.Signature(temporal_layout(cfg)))
    o : Out(stream.Signature(energy_layout(cfg)))
        Energies of both channels at each grid point, raster order over the
        ``width / 2`` x ``height / 2`` grid.
    """

    def __init__(self, *, cfg: Config, width: int, height: int, lanes: int = 1,
                 period: int = 0):
        check_grid(cfg, width, height)
        self._cfg, self._w, self._h, self._lanes = cfg, width, height, lanes
        s = cfg.stride
        self._period = self.period_of(cfg=cfg, period=period)
        LanedFilter.check(cfg, axis="x", width=width, height=height // s, lanes=lanes, grid=s)
        LanedFilter.check(cfg, axis="y", width=width // s, height=height, lanes=lanes, grid=s)
        code = shape_of(cfg.fx.spatial_mid)
        self._hg = LanedFilter(cfg=cfg, axis="x", kind="gabor", code=code, width=width,
                               height=height // s, period=self._period, lanes=lanes, grid=s)
        self._vg = LanedFilter(cfg=cfg, axis="y", kind="gabor", code=code,
                               width=width // s, height=height, period=self._period,
                               lanes=lanes, grid=s)
        super().__init__({"i": In(stream.Signature(temporal_layout(cfg))),
                          "o": Out(stream.Signature(energy_layout(cfg)))})

    @staticmethod
    def period_of(*, cfg: Config, period: int = 0) -> int:
        return combine_period(cfg, max(period, cfg.ns))

    @staticmethod
    def cycles_per_pixel(*, cfg: Config, lanes: int, period: int = 0) -> float:
        return GridGabor.period_of(cfg=cfg, period=period) / (cfg.stride ** 2 * lanes)

    def elaborate(self, platform):
        m = Module()
        cfg, w, h = self._cfg, self._w, self._h
        F = len(cfg.ft_pos)
        nsig = _signals(cfg)[1]
        m.submodules.hg = hg = self._hg
        m.submodules.vg = vg = self._vg
        elem = Signal(element_layout(data.ArrayLayout(shape_of(cfg.fx.spatial_mid), nsig)))
        for j in range(nsig):
            v = self.i.payload.re[j] if j < F else self.i.payload.im[j - F + 1]
            m.d.comb += elem.data[j].eq(v)
        # The vertical words wait in a queue of one row: the vertical filter computes an
        # output of grid row t as soon as row t + r's element of its column is in, and
        # then holds (input too) until the join takes it, which needs the horizontal
        # channel's row t, the words after the vertical row t + r.
        # The horizontal words wait in a queue of one row too, so that the two filters
        # compute side by side: without it the horizontal filter takes its row only as
        # fast as it computes it, the vertical words behind that row wait, and the two
        # filters take turns (their cycles per pixel add up).
        m.submodules.vq = vq = streams.queue(elem.shape(), w // cfg.stride + 16,
                                             registered=True)
        m.submodules.hq = hq = streams.queue(elem.shape(), w + 16, registered=True)
        m.d.comb += [vq.w_data.eq(elem.as_value()), hq.w_data.eq(elem.as_value()),
                     vg.i.payload.eq(vq.r_data), vg.i.valid.eq(vq.r_rdy),
                     vq.r_en.eq(vg.i.ready),
                     hg.i.payload.eq(hq.r_data), hg.i.valid.eq(hq.r_rdy),
                     hq.r_en.eq(hg.i.ready)]
        order = _Order(m, cfg, w, h, "io")
        is_h = order.part == H
        m.d.comb += [hq.w_en.eq(self.i.valid & is_h), vq.w_en.eq(self.i.valid & ~is_h),
                     self.i.ready.eq(Mux(is_h, hq.w_rdy, vq.w_rdy))]
        order.step(self.i.valid & self.i.ready)
        join_channels(m, hg.o, vg.o, self.o)
        return m
