"""The bit-accurate fixed-point model: the specification of the RTL.

Integer-only, stage by stage in the order and with the structure of the hardware; every
width, rounding and saturation rule is the RTL's, taken from ``cfg.fx``
(:class:`~tauflow.model.config.Formats`).  Same interface as
:class:`~tauflow.model.pipeline.FloatModel`: 8-bit frames in, flow, validity, divergence
and TTC out (as real values, plus the integer codes in ``FrameResult.codes``).

Stages (``s`` the rounding shift of each, :func:`shifts`):

1. DoG, separable: vertical Gaussians ``g1``, ``g2`` on the 8-bit pixels (line
   buffers) -> ``dog_mid``; horizontal ``g1``, ``g2`` -> difference -> ``dog``, the frame
   history word.  Taps exactly symmetric (pre-add), each Gaussian's codes sum to one.
2. Temporal Gabor over ``nt`` frames, only ``fT >= 0`` (``I(-fT) = conj I(fT)``), as
   pair sums and differences of the history (``d[c+u] + d[c-u]`` feeds the real part,
   ``d[c-u] - d[c+u]`` the imaginary part, shared by all frequencies) -> ``temporal``.
3. Spatial, per channel: Gauss across the channel's direction on the 17 real temporal
   signals -> ``spatial_mid``; then the Gabor along it as four real products
   ``P_rr, P_ri, P_ir, P_ii`` whose sums and differences give both ``+fT`` and ``-fT``
   -> ``spatial``; energy = re^2 + im^2, exact.  Horizontal channel: Gauss(y) over line
   buffers, Gabor(x) over shift registers.  Vertical channel: Gauss(x) over shift
   registers, Gabor(y) over line buffers.  For ``fT = 0`` only the ``+`` energy is formed
   (the two are equal but for rounding).
4. Features: ``log2`` by leading-one detector and a ``2**log_mantissa`` table
   (:func:`~tauflow.model.fixedpoint.log2_fixed`); normalised ``L(E) - L(sum E)``,
   opponent ``L(E+) - L(E-)``, or raw ``E >> raw_shift``; saturated to ``feature``.
5. Trees: integer compares on the node memory (:mod:`~tauflow.model.nodemem`); the sum
   of the tree outputs times ``1/M`` as a shift-add constant (:func:`average_terms`).
6. Divergence: ``vx(x+1) - vx(x-1) + vy(y+1) - vy(y-1)`` in flow codes (= 2 div);
   window sum ``S`` and valid count ``n`` over NS x NS; ``div_s = S * R[n] >> s`` with a
   reciprocal table over the counts the quarter rule lets through.
7. TTC code: the number of table boundaries (divergences of the midpoints between table
   entries) that ``div_s`` does not exceed; ``NO_COLLISION`` beyond the last entry or for
   non-positive divergence, ``INVALID`` where smoothing is invalid.

Float64 matrix products are used for the integer filters (fast), and
:func:`~tauflow.model.fixedpoint.to_int` checks every one is an exact integer (the
streaming form, :mod:`~tauflow.model.stream`, computes the same stages as banded
products and checks them the same way; ``run_reference`` runs these stage functions);
:func:`bounds` proves that every accumulator stays below ``2**47`` (a DSP48E1 P
register) and hence below ``2**53`` (exact in float64).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import ttc as fttc
from .config import Config, Fmt
from .energy import conv_matrix
from .fixedpoint import (bits_for, csd_reciprocal, log2_fixed, log2_table, quantize_symmetric,
                         round_shift, saturate, shift_add, to_int)
from .nodemem import QuantForest
from .pipeline import FloatModel, FrameResult, calibration_of, inside_mask

__all__ = ["FixedModel", "downsample", "downsample_shift", "Taps", "taps", "shifts", "energy_format", "energy_threshold_code",
           "average_terms", "recip_table", "ttc_boundaries", "ttc_codes", "ttc_from_code",
           "NO_COLLISION", "INVALID", "bounds", "op_counts", "gauss_dog",
           "gauss_first_energy", "gabor_energy"]


def NO_COLLISION(cfg: Config) -> int:
    """TTC code: receding, still, or beyond the table's last entry."""
    return (1 << cfg.fx.ttc_code_bits) - 2


def INVALID(cfg: Config) -> int:
    """TTC code: too few valid neighbours (or no energy)."""
    return (1 << cfg.fx.ttc_code_bits) - 1


@dataclass(frozen=True)
class Taps:
    """Quantised coefficients (full length, exactly symmetric where the filter is)."""

    dog1: np.ndarray
    dog2: np.ndarray
    temporal_re: np.ndarray  # (len(ft_pos), nt)
    temporal_im: np.ndarray
    gauss: np.ndarray        # (ns,)
    gabor_re: np.ndarray     # (len(fs), ns)
    gabor_im: np.ndarray


@lru_cache(maxsize=16)
def _taps(cfg: Config, fx) -> Taps:
    g1, g2 = cfg.dog_taps
    t = cfg.temporal_taps
    s = cfg.gabor_s_taps
    return Taps(
        quantize_symmetric(g1, fx.dog_coef, unit_sum=True),
        quantize_symmetric(g2, fx.dog_coef, unit_sum=True),
        np.stack([quantize_symmetric(h.real, fx.temporal_coef) for h in t]),
        np.stack([quantize_symmetric(h.imag, fx.temporal_coef, odd=True) for h in t]),
        quantize_symmetric(cfg.gauss_s_taps, fx.spatial_coef, unit_sum=True),
        np.stack([quantize_symmetric(h.real, fx.spatial_coef) for h in s]),
        np.stack([quantize_symmetric(h.imag, fx.spatial_coef, odd=True) for h in s]),
    )


def taps(cfg: Config) -> Taps:
    return _taps(cfg, cfg.fx)


def shifts(cfg: Config) -> dict:
    """Right shift (rounding half up) at the output of each stage."""
    fx = cfg.fx
    s = {
        "dog_mid": fx.dog_coef.frac + fx.pixel.frac - fx.dog_mid.frac,
        "dog": fx.dog_coef.frac + fx.dog_mid.frac - fx.dog.frac,
        "temporal": fx.temporal_coef.frac + fx.dog.frac - fx.temporal.frac,
        "spatial_mid": fx.spatial_coef.frac + fx.temporal.frac - fx.spatial_mid.frac,
        "spatial": fx.spatial_coef.frac + fx.spatial_mid.frac - fx.spatial.frac,
        # The window sum is of 2 s div (s = stride, a power of two): log2(2 s) more.
        "div": fx.recip_frac + fx.flow.frac + cfg.stride.bit_length() - fx.div.frac,
    }
    if fx.gauss_first:   # DoG -> Gauss (gauss_dog) -> temporal (spatial_mid); no "temporal" word
        del s["spatial_mid"]
        s["gauss_dog"] = fx.spatial_coef.frac + fx.dog.frac - fx.gauss_dog.frac
        s["temporal"] = fx.temporal_coef.frac + fx.gauss_dog.frac - fx.spatial_mid.frac
    bad = [k for k, v in s.items() if v < 0]
    if bad:
        raise ValueError(f"formats give a negative shift at {bad}: widen the accumulators")
    return s


def energy_format(cfg: Config) -> Fmt:
    """Energy = re^2 + im^2 of a ``spatial`` pair, exact (derived, never rounded)."""
    sp = cfg.fx.spatial
    return Fmt(2 * sp.width, 2 * sp.frac, False)


def energy_sum_format(cfg: Config) -> Fmt:
    e = energy_format(cfg)
    return Fmt(e.width + math.ceil(math.log2(cfg.n_features)), e.frac, False)


def energy_threshold_code(cfg: Config) -> int:
    """Smallest channel total (energy codes) counted as enough energy: the float
    threshold (intensities in [0, 1]) in pixel^2 codes, rounded up."""
    return math.ceil(cfg.energy_threshold * 255.0**2 * 2.0 ** energy_format(cfg).frac)


def average_terms(cfg: Config) -> list[tuple[int, int]]:
    """Shift-add form of ``1 / n_trees`` (:func:`~tauflow.model.fixedpoint.csd_reciprocal`)."""
    return csd_reciprocal(cfg.n_trees, cfg.fx.avg_max_error)


def recip_table(cfg: Config) -> tuple[int, np.ndarray]:
    """``(first count, R)``: ``R[n - first] = round(2**recip_frac / n)`` for every valid
    count ``n`` the quarter rule lets through."""
    n2 = cfg.smooth**2
    first = max(n2 - cfg.max_invalid, 1)
    n = np.arange(first, n2 + 1)
    return first, np.floor(2.0**cfg.fx.recip_frac / n + 0.5).astype(np.int64)


def ttc_boundaries(cfg: Config, cal=None) -> np.ndarray:
    """Divergence codes (``div`` format) between successive TTC table entries, then the
    one above the last entry: ``len(ttc_table)`` values, decreasing.  ``cal``
    (:class:`~tauflow.model.ttc.Calibration`) moves them to the measured
    divergences that stand for those true ones."""
    t = cfg.ttc_table
    mids = np.concatenate([(t[:-1] + t[1:]) / 2, [t[-1] + cfg.ttc_step / 2]])
    d = 2.0 / (mids * cfg.fps + cfg.latency)
    if cal is not None:
        d = cal.measured_div(d)
    return np.floor(d * 2.0**cfg.fx.div.frac).astype(np.int64)


def ttc_codes(div_s: np.ndarray, valid: np.ndarray, cfg: Config, cal=None) -> np.ndarray:
    """TTC code per pixel: table index ``0..len(ttc_table)-1`` (``ttc_min + k *
    ttc_step`` s), ``NO_COLLISION`` or ``INVALID``."""
    b = ttc_boundaries(cfg, cal)
    if len(cfg.ttc_table) > NO_COLLISION(cfg):
        raise ValueError("TTC table longer than the code reaches")
    k = (div_s[..., None] <= b[:-1]).sum(axis=-1)
    code = np.where(div_s <= b[-1], NO_COLLISION(cfg), k)
    return np.where(valid, code, INVALID(cfg)).astype(np.int64)


def ttc_from_code(code: np.ndarray, cfg: Config) -> np.ndarray:
    """Seconds: the table entry; ``inf`` for NO_COLLISION, NaN for INVALID."""
    table = np.concatenate([cfg.ttc_table, np.full((1 << cfg.fx.ttc_code_bits)
                                                   - len(cfg.ttc_table), np.nan)])
    t = table[np.minimum(code, len(table) - 1)]
    t = np.where(code == NO_COLLISION(cfg), np.inf, t)
    return np.where(code == INVALID(cfg), np.nan, t)


# --- the stages ------------------------------------------------------------------------

def downsample_shift(factor: int) -> tuple[int, int]:
    """``(shift, rounding constant)`` of the ``factor`` x ``factor`` block mean."""
    s = 2 * (factor.bit_length() - 1)
    if factor < 1 or 1 << (s // 2) != factor:
        raise ValueError(f"downsampling factor must be a power of 2, got {factor}")
    return s, (1 << s) >> 1


def downsample(frames: np.ndarray, factor: int) -> np.ndarray:
    """Mean of each ``factor`` x ``factor`` block of 8-bit pixels (``..., H, W``), round
    half up: the core's optional front stage (the paper's Section 4), so that a larger
    camera runs through a core built for the smaller frame."""
    frames = np.asarray(frames)
    if factor == 1:
        return frames
    s, rnd = downsample_shift(factor)
    *lead, h, w = frames.shape
    if h % factor or w % factor:
        raise ValueError(f"frame {w}x{h} is not a multiple of the downsampling factor {factor}")
    blocks = frames.astype(np.int64).reshape(*lead, h // factor, factor, w // factor, factor)
    return ((blocks.sum(axis=(-3, -1)) + rnd) >> s).astype(frames.dtype)


def _rows_filter(taps_: np.ndarray, x: np.ndarray, rows=None) -> np.ndarray:
    """Exact integer ``sum_k taps[k] x[n - k]`` along axis -2 at ``rows``."""
    m = conv_matrix(taps_.astype(np.float64), x.shape[-2], rows)
    return to_int(np.matmul(m, x.astype(np.float64)))


def _cols_filter(taps_: np.ndarray, x: np.ndarray, cols=None) -> np.ndarray:
    m = conv_matrix(taps_.astype(np.float64), x.shape[-1], cols)
    return to_int(np.matmul(x.astype(np.float64), m.T))


def _trace(trace, stage, acc):
    """Record an accumulator's range (tests compare it with :func:`bounds`)."""
    if trace is not None and np.size(acc):
        lo, hi = trace.get(stage, (0, 0))
        trace[stage] = (min(lo, int(np.min(acc))), max(hi, int(np.max(acc))))
    return acc


def dog(frames: np.ndarray, cfg: Config, trace: dict | None = None) -> np.ndarray:
    """DoG codes of uint8 frames ``(..., H, W)``.  ``trace``: accumulator ranges out."""
    fx, tp, sh = cfg.fx, taps(cfg), shifts(cfg)
    x = np.asarray(frames).astype(np.int64)
    acc = 0
    for q, sign, name in ((tp.dog1, 1, "g1"), (tp.dog2, -1, "g2")):
        v = _trace(trace, f"dog vertical {name}", _rows_filter(q, x))
        mid = saturate(round_shift(v, sh["dog_mid"]), fx.dog_mid)
        acc = acc + sign * _cols_filter(q, mid)
    _trace(trace, "dog horizontal g1 - g2", acc)
    return saturate(round_shift(acc, sh["dog"]), fx.dog)


def temporal(dogs: np.ndarray, cfg: Config, trace: dict | None = None):
    """``(re, im)`` codes ``(len(ft_pos), H, W)`` of an ``(nt, H, W)`` window of DoG codes
    (Gauss first, of one channel's Gauss outputs), oldest first, in
    ``Formats.temporal_word``; the pair sums and differences are formed once for all
    frequencies."""
    if dogs.shape[0] != cfg.nt:
        raise ValueError(f"temporal window needs {cfg.nt} frames, got {dogs.shape[0]}")
    fx, tp, sh = cfg.fx, taps(cfg), shifts(cfg)
    out_fmt = fx.temporal_word
    d = np.asarray(dogs, dtype=np.int64)
    c = cfg.nt // 2
    pair_sum = [d[c + u] + d[c - u] for u in range(1, c + 1)]
    pair_dif = [d[c - u] - d[c + u] for u in range(1, c + 1)]
    re, im = [], []
    for f in range(len(cfg.ft_pos)):
        hr, hi = tp.temporal_re[f, c:], tp.temporal_im[f, c:]
        a = hr[0] * d[c]
        b = np.zeros_like(a)
        for u in range(1, c + 1):
            a = a + hr[u] * pair_sum[u - 1]
            b = b + hi[u] * pair_dif[u - 1]
        _trace(trace, "temporal (all fT)", a)
        _trace(trace, "temporal (all fT)", b)
        re.append(saturate(round_shift(a, sh["temporal"]), out_fmt))
        im.append(saturate(round_shift(b, sh["temporal"]), out_fmt))
    return np.stack(re), np.stack(im)


def gauss_dog(dogs: np.ndarray, cfg: Config, axis: str, lines=None,
              trace: dict | None = None) -> np.ndarray:
    """Gauss-first order (``Formats.gauss_first``): the spatial Gauss of DoG codes
    ``(..., H, W)`` along ``axis`` ("y": at rows ``lines``, the horizontal channel's;
    "x": at columns ``lines``, the vertical channel's), in ``gauss_dog`` codes."""
    fx, tp, sh = cfg.fx, taps(cfg), shifts(cfg)
    filt = _rows_filter if axis == "y" else _cols_filter
    v = _trace(trace, "spatial Gauss of the DoG", filt(tp.gauss, dogs, lines))
    return saturate(round_shift(v, sh["gauss_dog"]), fx.gauss_dog)


def _energies(pr, pi_, qr, qi, cfg, trace=None):
    """Both-sign energies from the four products of each (fT, fS): ``(plus, minus)``."""
    fx, sh = cfg.fx, shifts(cfg)
    for v in (pr, pi_, qr, qi):
        _trace(trace, "spatial Gabor product", v)

    def out(v):
        _trace(trace, "spatial Gabor sum of two products", v)
        return saturate(round_shift(v, sh["spatial"]), fx.spatial)

    # (ar + i ai)(hr + i hi) and (ar + i ai)(hr - i hi)
    p_rr, p_ri, p_ir, p_ii = pr, pi_, qr, qi
    plus = out(p_rr - p_ii) ** 2 + out(p_ri + p_ir) ** 2
    minus = out(p_rr + p_ii) ** 2 + out(p_ir - p_ri) ** 2
    _trace(trace, "energy re^2 + im^2", plus)
    _trace(trace, "energy re^2 + im^2", minus)
    return plus, minus


def spatial_energy(re: np.ndarray, im: np.ndarray, cfg: Config, rows=None, cols=None,
                   trace: dict | None = None):
    """Energy codes ``(ex, ey)``, each ``(n_features, R, C)``, feature order as the float
    model's (``iT * len(fs) + iS``, ``fT`` ascending), from the temporal outputs ``re``,
    ``im`` (the temporal-first order; Gauss first: :func:`gauss_first_energy`)."""
    fx, tp, sh = cfg.fx, taps(cfg), shifts(cfg)
    if fx.gauss_first:
        raise ValueError("spatial_energy is the temporal-first order; Formats.gauss_first "
                         "needs gauss_first_energy")
    _, h, w = re.shape
    rows = np.arange(h) if rows is None else np.asarray(rows)
    cols = np.arange(w) if cols is None else np.asarray(cols)

    def mid(v):
        _trace(trace, "spatial Gauss", v)
        return saturate(round_shift(v, sh["spatial_mid"]), fx.spatial_mid)

    # Horizontal channel: Gauss(y) at the output rows, then Gabor(x).
    hr_, hi_ = mid(_rows_filter(tp.gauss, re, rows)), mid(_rows_filter(tp.gauss, im[1:], rows))
    # Vertical channel: Gauss(x) at the output columns, then Gabor(y).
    vr_, vi_ = mid(_cols_filter(tp.gauss, re, cols)), mid(_cols_filter(tp.gauss, im[1:], cols))
    return gabor_energy(hr_, hi_, vr_, vi_, cfg, rows, cols, trace)


def gauss_first_energy(dogs: np.ndarray, cfg: Config, rows=None, cols=None,
                       trace: dict | None = None):
    """:func:`spatial_energy`'s energies in the Gauss-first order
    (``Formats.gauss_first``) from an ``(nt, H, W)`` window of DoG codes: each channel's
    Gauss of every frame at the lines it needs (:func:`gauss_dog`), that channel's
    :func:`temporal`, then the Gabor pass."""
    _, h, w = dogs.shape
    rows = np.arange(h) if rows is None else np.asarray(rows)
    cols = np.arange(w) if cols is None else np.asarray(cols)
    hr_, hi_ = temporal(gauss_dog(dogs, cfg, "y", rows, trace), cfg, trace)
    vr_, vi_ = temporal(gauss_dog(dogs, cfg, "x", cols, trace), cfg, trace)
    return gabor_energy(hr_, hi_[1:], vr_, vi_[1:], cfg, rows, cols, trace)


def gabor_energy(hr_, hi_, vr_, vi_, cfg: Config, rows, cols, trace: dict | None = None):
    """The Gabor pass and energies of :func:`spatial_energy` from each channel's Gauss
    outputs (``spatial_mid`` codes): the horizontal channel's ``hr_`` ``(len(ft_pos), R,
    W)`` and ``hi_`` (``fT > 0`` only), along x at ``cols``; the vertical channel's
    ``vr_``, ``vi_`` ``(., H, C)`` along y at ``rows``."""
    tp = taps(cfg)
    c = cfg.ft_count
    nfs = len(cfg.fs)
    ex = np.empty((2 * c + 1, nfs, len(rows), len(cols)), dtype=np.int64)
    ey = np.empty_like(ex)
    for s in range(nfs):
        gr, gi = tp.gabor_re[s], tp.gabor_im[s]
        for out, ar, ai, filt, sel in ((ex, hr_, hi_, _cols_filter, cols),
                                       (ey, vr_, vi_, _rows_filter, rows)):
            p_rr, p_ri = filt(gr, ar, sel), filt(gi, ar, sel)
            p_ir, p_ii = filt(gr, ai, sel), filt(gi, ai, sel)
            zero = np.zeros_like(p_rr[:1])
            p_ir = np.concatenate([zero, p_ir])
            p_ii = np.concatenate([zero, p_ii])
            plus, minus = _energies(p_rr, p_ri, p_ir, p_ii, cfg, trace)
            out[c:, s] = plus
            out[c - 1::-1, s] = minus[1:]
    shape = (-1, len(rows), len(cols))
    return ex.reshape(shape), ey.reshape(shape)


@lru_cache(maxsize=4)
def _log_table(mantissa: int, frac: int) -> np.ndarray:
    return log2_table(mantissa, frac)


def features(e: np.ndarray, cfg: Config):
    """Feature codes ``(..., n_own)`` (features last) and channel totals from
    ``(n_features, ...)`` energy codes."""
    fx = cfg.fx
    total = e.sum(axis=0)
    f = np.moveaxis(e, 0, -1)
    table = _log_table(fx.log_mantissa, fx.log_frac)
    log = log2_fixed(f, fx.log_mantissa, fx.log_frac, table)
    if cfg.feature == "normalized":
        out = log - log2_fixed(total, fx.log_mantissa, fx.log_frac, table)[..., None]
    else:
        out = f >> fx.raw_shift
    parts = [out]
    if cfg.opponent:
        nfs, c = len(cfg.fs), cfg.ft_count
        lg = log.reshape(*log.shape[:-1], 2 * c + 1, nfs)
        opp = lg[..., c + 1:, :] - lg[..., c - 1::-1, :]
        parts.append(opp.reshape(*log.shape[:-1], c * nfs))
    return saturate(np.concatenate(parts, axis=-1), fx.feature), total


def divergence(vx, vy, ok_x, ok_y):
    """``2 div`` in flow codes (integer) and its validity; the frame edge is invalid."""
    div = np.zeros(vx.shape, dtype=np.int64)
    ok = np.zeros(vx.shape, dtype=bool)
    div[1:-1, 1:-1] = (vx[1:-1, 2:] - vx[1:-1, :-2]) + (vy[2:, 1:-1] - vy[:-2, 1:-1])
    ok[1:-1, 1:-1] = ok_x[1:-1, 2:] & ok_x[1:-1, :-2] & ok_y[2:, 1:-1] & ok_y[:-2, 1:-1]
    return np.where(ok, div, 0), ok


def smooth(div2: np.ndarray, ok: np.ndarray, cfg: Config):
    """``(div_s codes, valid, S, count)``: windowed sum, valid count and the mean by the
    reciprocal table."""
    n = cfg.smooth
    s = fttc.box_sum(np.where(ok, div2, 0).astype(np.int64), n)
    count = fttc.box_sum(ok.astype(np.int64), n)
    valid = (n * n - count) <= cfg.max_invalid
    first, r = recip_table(cfg)
    rec = r[np.clip(count - first, 0, len(r) - 1)]
    ds = saturate(round_shift(s * rec, shifts(cfg)["div"]), cfg.fx.div)
    return np.where(valid, ds, 0), valid, s, count


# --- interval analysis and operation counts ---------------------------------------------

def _dot_range(q: np.ndarray, lo: int, hi: int) -> tuple[int, int]:
    q = np.asarray(q, dtype=object)
    pos = int(sum(v for v in q if v > 0))
    neg = int(sum(v for v in q if v < 0))
    return pos * lo + neg * hi, pos * hi + neg * lo


def _shift_range(r, s):
    return tuple(int(round_shift(np.int64(v), s)) for v in r)


def bounds(cfg: Config) -> list[dict]:
    """Interval analysis over every pixel input 0..255: for each accumulator its range,
    the width it needs, and whether the stage's output saturation can act.

    Each row: ``stage``, ``lo``, ``hi`` (accumulator codes), ``bits`` (needed),
    ``out`` (format), ``saturates`` (the rounded range exceeds the format).
    """
    fx, tp, sh = cfg.fx, taps(cfg), shifts(cfg)
    rows = []

    def add(stage, r, out: Fmt | None, s=0):
        row = {"stage": stage, "lo": int(r[0]), "hi": int(r[1]), "bits": bits_for(*r),
               "out": str(out) if out else "", "saturates": False}
        if out is not None:
            o = _shift_range(r, s)
            row["saturates"] = o[0] < out.min or o[1] > out.max
        rows.append(row)
        return (max(out.min, _shift_range(r, s)[0]), min(out.max, _shift_range(r, s)[1])) \
            if out is not None else r

    px = (fx.pixel.min, fx.pixel.max)
    mid1 = add("dog vertical g1", _dot_range(tp.dog1, *px), fx.dog_mid, sh["dog_mid"])
    mid2 = add("dog vertical g2", _dot_range(tp.dog2, *px), fx.dog_mid, sh["dog_mid"])
    h1, h2 = _dot_range(tp.dog1, *mid1), _dot_range(tp.dog2, *mid2)
    d = add("dog horizontal g1 - g2", (h1[0] - h2[1], h1[1] - h2[0]), fx.dog, sh["dog"])
    if fx.gauss_first:
        d = add("spatial Gauss of the DoG", _dot_range(tp.gauss, *d), fx.gauss_dog,
                sh["gauss_dog"])
    t = (0, 0)
    for f in range(len(cfg.ft_pos)):
        for part, q in (("re", tp.temporal_re[f]), ("im", tp.temporal_im[f])):
            r = _dot_range(q, *d)
            t = (min(t[0], r[0]), max(t[1], r[1]))
    t = add("temporal (all fT)", t, fx.temporal_word, sh["temporal"])
    m = t if fx.gauss_first else add("spatial Gauss", _dot_range(tp.gauss, *t),
                                     fx.spatial_mid, sh["spatial_mid"])
    p = (0, 0)
    for s in range(len(cfg.fs)):
        for q in (tp.gabor_re[s], tp.gabor_im[s]):
            r = _dot_range(q, *m)
            p = (min(p[0], r[0]), max(p[1], r[1]))
    add("spatial Gabor product", p, None)
    sp = add("spatial Gabor sum of two products", (2 * p[0], 2 * p[1]), fx.spatial,
             sh["spatial"])
    emax = 2 * max(sp[0] ** 2, sp[1] ** 2)
    add("energy re^2 + im^2", (0, emax), energy_format(cfg))
    add("energy channel total", (0, emax * cfg.n_features), energy_sum_format(cfg))
    lmax = (energy_sum_format(cfg).width) << fx.log_frac
    add("log2 feature difference", (-lmax, lmax), fx.feature)
    terms = average_terms(cfg)
    a = (cfg.n_trees * fx.leaf.min, cfg.n_trees * fx.leaf.max)
    add("tree sum", a, None)
    g = max(s for _, s in terms)
    k = sum(sg << (g - s) for sg, s in terms)
    add("shift-add average", (a[0] * k, a[1] * k), fx.flow, g)
    dv = (2 * (fx.flow.min - fx.flow.max), 2 * (fx.flow.max - fx.flow.min))
    add("divergence (2 div)", dv, None)
    n2 = cfg.smooth**2
    ssum = (dv[0] * n2, dv[1] * n2)
    add("smoothing window sum", ssum, None)
    _, r = recip_table(cfg)
    add("window sum x reciprocal", (ssum[0] * int(r.max()), ssum[1] * int(r.max())), fx.div,
        sh["div"])
    return rows


def op_counts(cfg: Config) -> dict:
    """Multiplications and additions per camera pixel, for the direct form of each
    stage and for the form the model and RTL use (separable, symmetric pre-add,
    ``fT >= 0`` only, four real products per complex spatial filter), both at stride 1;
    ``grid``: the used form on the probe grid of ``cfg.stride``."""
    n, nt, ns = cfg.dog_size, cfg.nt, cfg.ns
    F, S = len(cfg.ft_pos), len(cfg.fs)
    nf_all = len(cfg.ft)
    half, half_t, half_s = n // 2 + 1, nt // 2 + 1, ns // 2 + 1
    direct = {
        "DoG (2-D {0}x{0})".format(n): (n * n, n * n - 1),
        "temporal Gabor (all fT, complex taps)": (2 * nf_all * nt, 2 * nf_all * (nt - 1)),
        "spatial Gauss (complex input)": (2 * 2 * nf_all * ns, 2 * 2 * nf_all * (ns - 1)),
        "spatial Gabor (complex x complex)": (2 * nf_all * S * 4 * ns,
                                              2 * nf_all * S * (4 * (ns - 1) + 2)),
        "energy": (2 * cfg.n_features * 2, 2 * cfg.n_features),
    }
    real_signals = F + (F - 1)              # fT = 0 has no imaginary part
    temporal_ops = ((F - 1) * (half_t + half_t - 1) + half_t,
                    2 * (nt // 2) + (F - 1) * (nt - 2) + (nt // 2))
    dog_ops = (4 * half, 4 * (n - 1) + 1)
    gabor_ops = (2 * S * ((F - 1) * 2 * (2 * half_s - 1) + (2 * half_s - 1)),
                 2 * S * ((F - 1) * (2 * (2 * ns - 3) + 4) + (2 * ns - 3)))
    energy_ops = (2 * S * ((F - 1) * 4 + 2), 2 * S * ((F - 1) * 2 + 1))
    s = cfg.stride
    # On the probe grid (stride s), per camera pixel, each stage runs at a rate: the DoG
    # at every pixel; the Gabor pass, the energies and the trees at the grid points
    # (1 / s^2).  Temporal first, the temporal filter runs at every pixel and each
    # channel's Gauss (along y in the horizontal channel, along x in the vertical one)
    # on every s-th line across it (1 / s); Gauss first (Formats.gauss_first), each
    # channel's Gauss and its own temporal filter both on every s-th line (1 / s each).
    if cfg.fx.gauss_first:
        staged = [("DoG (2 separable Gaussians, pre-add)", dog_ops, 1),
                  ("spatial Gauss of the DoG (2 ch., pre-add)",
                   (2 * half_s, 2 * (ns - 1)), 1 / s),
                  ("temporal Gabor (fT >= 0, pre-add, 2 ch.)",
                   (2 * temporal_ops[0], 2 * temporal_ops[1]), 1 / s)]
    else:
        staged = [("DoG (2 separable Gaussians, pre-add)", dog_ops, 1),
                  ("temporal Gabor (fT >= 0, pre-add)", temporal_ops, 1),
                  ("spatial Gauss (real signals, pre-add)",
                   (2 * real_signals * half_s, 2 * real_signals * (ns - 1)), 1 / s)]
    staged += [("spatial Gabor (4 real products, pre-add)", gabor_ops, 1 / s**2),
               ("energy", energy_ops, 1 / s**2)]
    used = {k: v for k, v, _ in staged}
    tot = lambda d: (sum(v[0] for v in d.values()), sum(v[1] for v in d.values()))  # noqa: E731
    grid = {k: (m * r, a * r) for k, (m, a), r in staged}
    return {"direct": direct, "used": used, "direct_total": tot(direct),
            "used_total": tot(used), "stride": s, "grid": grid, "grid_total": tot(grid),
            "gauss_first": cfg.fx.gauss_first,
            "tree_compares": 2 * cfg.n_trees * cfg.max_depth,
            "grid_tree_compares": 2 * cfg.n_trees * cfg.max_depth / s**2}


# --- the model -------------------------------------------------------------------------

class FixedModel:
    """Bit-accurate model with :class:`~tauflow.model.pipeline.FloatModel`'s interface.

    ``flow_window`` and ``run`` return real values (codes times their LSB, exact) so the
    evaluations treat both models alike; ``FrameResult.codes`` holds the integers the
    RTL produces (``vx``, ``vy``, ``div2``, ``div_s``, ``ttc``).
    """

    method = "forest"

    def __init__(self, cfg: Config, forest):
        fc = forest.config
        if ((fc.n_inputs, fc.feature, fc.opponent, fc.cross_channel)
                != (cfg.n_inputs, cfg.feature, cfg.opponent, cfg.cross_channel)):
            raise ValueError("forest was trained on other features than this configuration's")
        self.cfg = cfg
        self.forest = forest
        self.qforest = forest if isinstance(forest, QuantForest) else QuantForest.from_forest(
            forest, cfg)
        self._terms = average_terms(cfg)
        self._thr = energy_threshold_code(cfg)
        self.cal = calibration_of(forest, cfg)

    is_fixed = True

    def dog(self, frame: np.ndarray) -> np.ndarray:
        return dog(frame, self.cfg)

    def stream_taps(self) -> dict:
        """The integer taps, shifts and energy threshold code, for
        :mod:`~tauflow.model.stream` (keys as ``FloatModel.stream_taps``, and ``shifts``)."""
        tp = taps(self.cfg)
        return {"dog": (tp.dog1, tp.dog2), "gauss": tp.gauss, "gabor_re": tp.gabor_re,
                "gabor_im": tp.gabor_im, "temporal_re": tp.temporal_re,
                "temporal_im": tp.temporal_im, "threshold": self._thr,
                "shifts": shifts(self.cfg)}

    inside = FloatModel.inside

    def energies(self, dogs, rows=None, cols=None):
        if self.cfg.fx.gauss_first:
            return gauss_first_energy(dogs, self.cfg, rows, cols)
        re, im = temporal(dogs, self.cfg)
        return spatial_energy(re, im, self.cfg, rows, cols)

    def inputs(self, own, other):
        f, total = features(own, self.cfg)
        if self.cfg.cross_channel:
            g, _ = features(other, self.cfg)
            f = np.concatenate([f, g], axis=-1)
        return f, total

    def speed_codes(self, own, other, reference: bool = False):
        """``reference``: the NumPy walk (``QuantForest.traverse``) instead of the
        compiled one (the same integer comparisons)."""
        f, total = self.inputs(own, other)
        x = f.reshape(-1, f.shape[-1])
        leaves = self.qforest.traverse(x)[0] if reference else self.qforest.leaves_fast(x)
        v = saturate(shift_add(leaves.sum(axis=0), self._terms), self.cfg.fx.flow)
        return v.reshape(total.shape), total >= self._thr

    def flow_codes(self, dogs, rows=None, cols=None, reference: bool = False):
        ex, ey = self.energies(dogs, rows, cols)
        vx, ok_x = self.speed_codes(ex, ey, reference)
        vy, ok_y = self.speed_codes(ey, ex, reference)
        inside = inside_mask(self.cfg, dogs.shape[-2:], rows, cols)
        return vx, vy, ok_x & inside, ok_y & inside

    def flow_from_dogs(self, dogs, rows=None, cols=None, reference: bool = False):
        vx, vy, ox, oy = self.flow_codes(dogs, rows, cols, reference)
        lsb = self.cfg.fx.flow.lsb
        return vx * lsb, vy * lsb, ox, oy

    def flow_window(self, frames, rows=None, cols=None):
        frames = np.asarray(frames)
        if frames.shape[0] != self.cfg.nt:
            raise ValueError(f"a window is {self.cfg.nt} frames, got {frames.shape[0]}")
        return self.flow_from_dogs(dog(frames, self.cfg), rows, cols)

    def from_codes(self, index, vx, vy, ok_x, ok_y) -> FrameResult:
        """The result of whole-frame flow codes: sampled on the probe grid
        (``cfg.stride`` = s), then ``div2`` (2 s div in flow codes: the grid neighbours
        are s pixels apart), smoothing and the TTC code there."""
        cfg = self.cfg
        g = cfg.grid
        vx, vy, ok_x, ok_y = g(vx), g(vy), g(ok_x), g(ok_y)
        div2, ok = divergence(vx, vy, ok_x, ok_y)
        ds, valid, _, _ = smooth(div2, ok, cfg)
        code = ttc_codes(ds, valid, cfg, self.cal)
        lsb = cfg.fx.flow.lsb
        return FrameResult(index, vx * lsb, vy * lsb, ok_x, ok_y,
                           div2 * lsb / (2 * cfg.stride), ok,
                           ds * cfg.fx.div.lsb, valid, ttc_from_code(code, cfg),
                           codes={"vx": vx, "vy": vy, "div2": div2, "div_s": ds, "ttc": code})

    def from_flow(self, index, vx, vy, valid_x, valid_y) -> FrameResult:
        scale = 2.0**self.cfg.fx.flow.frac
        return self.from_codes(index, to_int(np.asarray(vx) * scale),
                               to_int(np.asarray(vy) * scale), valid_x, valid_y)

    def window_result(self, index: int, dogs: np.ndarray, reference: bool = False) -> FrameResult:
        return self.from_codes(index, *self.flow_codes(dogs, reference=reference))

    stream = FloatModel.stream
    run = FloatModel.run
    run_reference = FloatModel.run_reference
