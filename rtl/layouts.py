"""Every stream payload of the tauflow core, in one module.

Pixel streams carry one beat per pixel in raster order.  Framing follows the Xilinx
video convention of the core's AXI4-Stream ports: ``sof`` (start of frame, ``tuser``) on
the first pixel of a frame, ``eol`` (end of line, ``tlast``) on the last pixel of each
line.  Stages inside the core know the frame size from their parameters; they pass the
framing bits along with their results, so every stage emits exactly one beat per input
beat, in the same order.

The cocotb testbenches pack and unpack beats with these same layouts
(``tauflow.sim.payload``), never with hand-written bit offsets.
"""

from __future__ import annotations

from amaranth.hdl import signed, unsigned
from amaranth.lib import data

from tauflow.model.config import Fmt

__all__ = ["shape_of", "framed"]


def shape_of(fmt: Fmt):
    """Amaranth shape of a fixed-point format."""
    return signed(fmt.width) if fmt.signed else unsigned(fmt.width)


def framed(fields: dict) -> data.StructLayout:
    """A pixel-stream payload: ``fields`` then the ``sof`` / ``eol`` framing bits."""
    return data.StructLayout({**fields, "sof": 1, "eol": 1})


# --- DoG, windows, divergence, smoothing, TTC (dog.py, line_window.py, row_window.py,
# fir.py, column_sum.py, row_sum.py, divergence.py, smooth.py, ttc_lut.py) -------------

def element_layout(elem) -> data.StructLayout:
    """One element per pixel: the input of a window stage."""
    return framed({"data": elem})


def window_layout(elem, size: int) -> data.StructLayout:
    """The ``size`` elements around a pixel, ``win[0]`` the farthest back (top or left),
    ``win[size // 2]`` the pixel itself."""
    return framed({"win": data.ArrayLayout(elem, size)})


def pixel_layout(cfg) -> data.StructLayout:
    """8-bit input pixel (``cfg.fx.pixel``)."""
    return framed({"pixel": shape_of(cfg.fx.pixel)})


def dog_layout(cfg) -> data.StructLayout:
    """DoG code (``cfg.fx.dog``), the frame-history word."""
    return framed({"dog": shape_of(cfg.fx.dog)})


def flow_layout(cfg) -> data.StructLayout:
    """Flow codes ``vx``, ``vy`` (``cfg.fx.flow``) and their validity bits."""
    f = shape_of(cfg.fx.flow)
    return framed({"vx": f, "vy": f, "ok_x": 1, "ok_y": 1})


def div2_shape(cfg):
    """``2 div`` in flow codes: ``vx(x+1) - vx(x-1) + vy(y+1) - vy(y-1)``, exact."""
    from tauflow.model.fixedpoint import bits_for
    fl = cfg.fx.flow
    return signed(bits_for(2 * (fl.min - fl.max), 2 * (fl.max - fl.min)))


def div2_layout(cfg) -> data.StructLayout:
    """Divergence (``2 div``, flow codes; 0 where invalid) and its validity."""
    return framed({"div2": div2_shape(cfg), "ok": 1})


def div_s_layout(cfg) -> data.StructLayout:
    """Smoothed divergence (``cfg.fx.div``; 0 where invalid) and its validity."""
    return framed({"div_s": shape_of(cfg.fx.div), "valid": 1})


def ttc_layout(cfg) -> data.StructLayout:
    """TTC code (``cfg.fx.ttc_code_bits`` bits): table index, NO_COLLISION or INVALID."""
    return framed({"ttc": unsigned(cfg.fx.ttc_code_bits)})


__all__ += ["element_layout", "window_layout", "pixel_layout", "dog_layout", "flow_layout",
            "div2_shape", "div2_layout", "div_s_layout", "ttc_layout"]


# --- forest (tree_engine.py, forest.py) --------------------------------------------------

def features_layout(cfg) -> data.ArrayLayout:
    """One channel's forest inputs: ``cfg.n_inputs`` words of ``cfg.fx.feature``, in the
    model's order (:func:`tauflow.model.fixed.FixedModel.inputs`)."""
    return data.ArrayLayout(shape_of(cfg.fx.feature), cfg.n_inputs)


def forest_in_layout(cfg) -> data.StructLayout:
    """Input of the forest stage: both channels' feature vectors (``feat_x`` for the
    horizontal channel's own features, ``feat_y`` the vertical's) and the channels'
    energy-valid bits, passed through to :func:`flow_layout`."""
    f = features_layout(cfg)
    return framed({"feat_x": f, "feat_y": f, "ok_x": 1, "ok_y": 1})


def node_layout(cfg) -> data.StructLayout:
    """A node memory word (:mod:`tauflow.model.nodemem`), fields from the least
    significant: ``right`` child address (the left child is the next word),
    ``threshold`` (signed, the feature format; at a leaf the leaf value sign-extended),
    ``feature`` index (all ones at a leaf)."""
    fx = cfg.fx
    a = unsigned(fx.node_addr_bits)
    return data.StructLayout({"right": a,
                              "threshold": signed(fx.feature.width),
                              "feature": unsigned(fx.node_feature_bits)})


__all__ += ["features_layout", "forest_in_layout", "node_layout"]


# --- temporal Gabor (frame_history.py, temporal_gabor.py) -------------------------------

def temporal_layout(cfg) -> data.StructLayout:
    """Temporal Gabor outputs of a pixel: ``re[f]``, ``im[f]`` (``cfg.fx.temporal_word``) for
    each non-negative frequency ``cfg.ft_pos[f]`` (``im[0]``, at ``fT = 0``, is always 0),
    and ``full``: the ``cfg.nt``-frame window behind them was all input (before that the
    codes are don't-care)."""
    t = data.ArrayLayout(shape_of(cfg.fx.temporal_word), len(cfg.ft_pos))
    return framed({"re": t, "im": t, "full": 1})


def history_layout(cfg) -> data.StructLayout:
    """A pixel's ``cfg.nt``-frame window of DoG codes (``cfg.fx.dog``), ``win[0]`` the
    oldest frame, ``win[nt - 1]`` the pixel's own (newest) frame, and ``full``: all
    ``nt`` words are of input frames (``nt - 1`` frames were taken before this one).
    The output of a frame store (:class:`~tauflow.rtl.frame_history.FrameHistory`'s
    on-chip banks or the external-memory :mod:`~tauflow.rtl.ddr_history`), the input of
    :class:`~tauflow.rtl.temporal_gabor.TemporalGabor` built with ``history="external"``."""
    return framed({"win": data.ArrayLayout(shape_of(cfg.fx.dog), cfg.nt), "full": 1})


__all__ += ["temporal_layout", "history_layout"]


# --- spatial energy, features (spatial_energy.py, features.py) --------------------------

def energies_shape(cfg) -> data.ArrayLayout:
    """One channel's energies: ``cfg.n_features`` codes of
    :func:`tauflow.model.fixed.energy_format` (unsigned), feature ``iT * len(fs) + iS``."""
    from tauflow.model.fixed import energy_format
    return data.ArrayLayout(shape_of(energy_format(cfg)), cfg.n_features)


def energy_layout(cfg) -> data.StructLayout:
    """Energies of both channels of a pixel: ``ex`` (horizontal), ``ey`` (vertical)."""
    e = energies_shape(cfg)
    return framed({"ex": e, "ey": e})


__all__ += ["energies_shape", "energy_layout"]


# --- the core (core.py) -------------------------------------------------------------------

def result_layout(cfg, debug: bool = False) -> data.StructLayout:
    """One result per input pixel: the TTC code (:func:`ttc_layout`), ``valid`` (the code
    is a table index or NO_COLLISION and the frame's window is whole and well formed);
    with ``debug`` also the pixel's ``vx``, ``vy`` (``cfg.fx.flow``) and smoothed
    divergence ``div_s`` (``cfg.fx.div``)."""
    fields = {"ttc": unsigned(cfg.fx.ttc_code_bits), "valid": 1}
    if debug:
        fields |= {"vx": shape_of(cfg.fx.flow), "vy": shape_of(cfg.fx.flow),
                   "div_s": shape_of(cfg.fx.div)}
    return framed(fields)


__all__ += ["result_layout"]
