"""Integer primitives of the bit-accurate model: rounding, saturation, quantisation,
leading-one log2, shift-add constants.  Each is the rule the RTL implements, named once.

All functions work on numpy ``int64`` arrays (or Python ints).
"""

from __future__ import annotations

import math

import numpy as np

from .config import Fmt

__all__ = ["round_shift", "saturate", "quantize", "quantize_symmetric", "to_int",
           "log2_table", "log2_fixed", "csd_reciprocal", "shift_add", "bits_for"]


def to_int(x) -> np.ndarray:
    """Integer-valued float64 (an exact matrix product) to int64, checked exact."""
    r = np.rint(x)
    if not np.array_equal(r, x):
        raise ArithmeticError("a product that should be an exact integer is not")
    return r.astype(np.int64)


def round_shift(x, s: int):
    """Divide by ``2**s`` rounding half up: ``(x + 2**(s-1)) >> s`` (arithmetic shift).

    ``s <= 0`` shifts left (exact).  This is the only rounding rule of the datapath: an
    adder of the constant ``2**(s-1)`` in front of the wires that drop ``s`` bits.
    """
    x = np.asarray(x, dtype=np.int64)
    if s <= 0:
        return x << (-s)
    return (x + (1 << (s - 1))) >> s


def saturate(x, fmt: Fmt):
    """Clamp codes into ``fmt`` (the RTL's saturating output stage), never wrap."""
    return np.clip(np.asarray(x, dtype=np.int64), fmt.min, fmt.max)


def quantize(v, fmt: Fmt):
    """Real values to codes of ``fmt``: round half up, then saturate."""
    c = np.floor(np.asarray(v, dtype=np.float64) * 2.0**fmt.frac + 0.5).astype(np.int64)
    return saturate(c, fmt)


def quantize_symmetric(h: np.ndarray, fmt: Fmt, *, odd: bool = False, unit_sum: bool = False):
    """Quantise taps of odd length symmetric about the centre (``odd``: antisymmetric).

    The half from the centre on is quantised and mirrored, so the codes are exactly
    (anti)symmetric and the hardware may pre-add the pair sharing a coefficient.
    ``unit_sum`` adjusts the centre tap so the codes sum to exactly ``2**frac`` (unit DC
    gain: the DoG's two Gaussians then cancel exactly on a flat image).
    """
    h = np.asarray(h, dtype=np.float64)
    n = len(h)
    c = n // 2
    half = quantize(h[c:], fmt)
    if odd:
        half[0] = 0
        full = np.concatenate([-half[:0:-1], half])
    else:
        full = np.concatenate([half[:0:-1], half])
    if unit_sum:
        full[c] += (1 << fmt.frac) - full.sum()
        if not fmt.min <= full[c] <= fmt.max:
            raise ValueError("centre tap does not fit its format after normalisation")
    return full


def log2_table(mantissa_bits: int, frac: int) -> np.ndarray:
    """``T[m] = round(log2(1 + m / 2**k) * 2**frac)`` for the k mantissa bits below the
    leading one."""
    m = np.arange(1 << mantissa_bits)
    return np.floor(np.log2(1.0 + m / (1 << mantissa_bits)) * 2.0**frac + 0.5).astype(np.int64)


def log2_fixed(x, mantissa_bits: int, frac: int, table: np.ndarray | None = None):
    """log2 of positive integer codes, in units of ``2**-frac``: leading-one position
    ``p`` plus the table entry of the ``mantissa_bits`` bits that follow it (truncated).
    Codes below 1 are taken as 1 (log 0).
    """
    x = np.maximum(np.asarray(x, dtype=np.int64), 1)
    if int(x.max(initial=1)) >= 1 << 52:
        raise OverflowError("log2_fixed handles codes below 2**52")
    t = log2_table(mantissa_bits, frac) if table is None else table
    _, e = np.frexp(x.astype(np.float64))
    p = e.astype(np.int64) - 1                        # x in [2**p, 2**(p+1))
    k = mantissa_bits
    up = np.maximum(k - p, 0)
    down = np.maximum(p - k, 0)
    m = ((x << up) >> down) & ((1 << k) - 1)
    return (p << frac) + t[m]


def csd_reciprocal(m: int, max_rel_error: float) -> list[tuple[int, int]]:
    """Signed powers of two ``[(sign, shift), ...]`` whose sum approximates ``1 / m``
    within ``max_rel_error`` (greedy, each term the power of two nearest the residue).

    For ``m = 20`` the first three terms are the paper's ``2**-4 - 2**-6 + 2**-8``.
    """
    if m < 1:
        raise ValueError("m must be positive")
    target = 1.0 / m
    terms: list[tuple[int, int]] = []
    acc = 0.0
    while abs(acc - target) > max_rel_error * target:
        r = target - acc
        s = int(round(-math.log2(abs(r))))
        sign = 1 if r > 0 else -1
        terms.append((sign, s))
        acc += sign * 2.0**-s
        if len(terms) > 32:
            raise ValueError("no short shift-add form")
    return terms


def csd_value(terms) -> float:
    return sum(sg * 2.0**-s for sg, s in terms)


def shift_add(a, terms):
    """``round(a * sum(sign * 2**-shift))``: the terms summed exactly on a wider word
    (``a << (G - shift)``, ``G`` the largest shift), then one rounding by ``G``."""
    a = np.asarray(a, dtype=np.int64)
    g = max(s for _, s in terms)
    acc = sum(sg * (a << (g - s)) for sg, s in terms)
    return round_shift(acc, g)


def bits_for(lo: int, hi: int) -> int:
    """Width of the smallest two's-complement (``lo < 0``) or unsigned word holding
    ``lo..hi``."""
    if lo < 0:
        return max(int(hi).bit_length(), int(-lo - 1).bit_length()) + 1
    return max(int(hi).bit_length(), 1)
