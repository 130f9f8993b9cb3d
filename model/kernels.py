"""Compiled (Numba) per-pixel kernels of the streaming models: energies and forest inputs.

One pass per pixel replaces the NumPy form's dozen whole-block passes (each combination
of the four real Gabor products, its rounding, its square, the sum, the ``log2``, the
clip), so a block's products are read once and its features written once,
feature-major: the layout the forest walk reads.  Each feature's values of a line's
pixels lie side by side, written as whole runs, and the neighbouring pixels a tree walks
one after the other, which mostly take the same branches, read the same cache lines.
Each kernel computes exactly what the NumPy form in :mod:`~tauflow.model.stream`
computes, operation for operation, in the same order:

* float model: ``(rr - ii)^2 + (ri + ir)^2`` (``+fT``) and ``(rr + ii)^2 + (ir - ri)^2``
  (``-fT``), the total summed feature by feature in feature order (NumPy's reduction
  over the first axis), ``log2`` by the same C library function, each feature rounded
  once to float32: bit-identical results;
* fixed-point model: every product checked an exact integer, rounded half up and
  saturated by the same float64 operations (exact on integers below ``2**53``), the
  ``log2`` of :func:`~tauflow.model.fixedpoint.log2_fixed` (leading one by ``frexp``,
  the mantissa bits truncated, one table), saturated to the feature word.

* the forest walk (:func:`forest_walk`, :func:`forest_sum`, and without branches on
  complete trees :func:`forest_sum_heap`): the comparisons of
  :meth:`~tauflow.model.forest.Forest.leaf_index` on the trees of
  :class:`~tauflow.model.forest.CompiledTrees`, the leaves summed tree after tree (the
  order NumPy's ``sum(axis=0)`` over the ``(T, n)`` leaves adds them in, so the mean and
  the integer sum are bit-identical to the gathered form).

Formats, shifts and the table come in as arguments (from ``cfg.fx``); nothing here
knows a width.  ``tests/test_model_stream.py`` holds the kernels to the NumPy form.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["energy_features_float", "energy_features_fixed", "round_sat_checked", "log2_array",
           "forest_walk", "forest_sum", "forest_sum_heap"]

_OPTS = dict(nogil=True, cache=True, boundscheck=False, fastmath=False, error_model="numpy")


@njit(**_OPTS)
def _round_sat(v, half, scale, lo, hi):
    """:func:`~tauflow.model.stream._round_sat` of one integer-valued float64
    (``half = 2**(s-1)``, ``scale = 2**-s``; ``half = 0`` for ``s <= 0``)."""
    if half != 0.0:
        v = np.floor((v + half) * scale)
    else:
        v = v * scale
    return min(max(v, lo), hi)


# fdlibm's e_log.c: log(1 + f) = f - hfsq + s * (hfsq + R(s^2)), s = f / (2 + f)
_LG = (6.666666666666735130e-01, 3.999999999940941908e-01, 2.857142874366239149e-01,
       2.222219843214978396e-01, 1.818357216161805012e-01, 1.531383769920937332e-01,
       1.479819860511658591e-01)
_INV_LN2 = 1.4426950408889634
_MANT = (1 << 52) - 1
_SQRT2_MANT = 0x6A09E667F3BCD                     # the fraction bits of sqrt(2)
#: ``e`` in the low bits of a float64 whose exponent is that of ``2**52``: the float is
#: ``2**52 + e``, so subtracting ``_EXP_OFF`` gives the unbiased exponent exactly (no
#: int64-to-float conversion, which AVX2 lacks, so the loop stays vectorised)
_EXP_BITS = 0x4330000000000000
_EXP_OFF = 4503599627370496.0 + 1023.0


@njit(**_OPTS)
def log2_array(x, out, exps, mants):
    """``out = log2(x)`` of positive normal float64s (contiguous 1-D), within a few
    units in the last place of the C library's ``log2`` (fdlibm's ``log`` of the
    fraction, reduced to ``[sqrt(1/2), sqrt(2))``, times ``1/ln 2``, plus the exponent),
    in loops the compiler vectorises.  ``exps``, ``mants``: int64 scratch of
    ``x``'s size (the exponents kept as float64 bits, ``_EXP_BITS``)."""
    lg1, lg2, lg3, lg4, lg5, lg6, lg7 = _LG
    xi = x.view(np.int64)
    for j in range(x.size):
        b = xi[j]
        big = np.int64((b & _MANT) > _SQRT2_MANT)
        exps[j] = np.int64(_EXP_BITS) + (b >> 52) + big
        mants[j] = ((b & _MANT) | (np.int64(1023) << 52)) - (big << 52)
    m = mants.view(np.float64)
    ef = exps.view(np.float64)
    for j in range(x.size):
        f = m[j] - 1.0
        s = f / (2.0 + f)
        z = s * s
        w = z * z
        r = z * (lg1 + w * (lg3 + w * (lg5 + w * lg7))) + w * (lg2 + w * (lg4 + w * lg6))
        hfsq = 0.5 * f * f
        out[j] = (f - (hfsq - s * (hfsq + r))) * _INV_LN2 + (ef[j] - _EXP_OFF)


@njit(**_OPTS)
def _line_total(e, t, total, q0, n2, nf, keep, en, i, n):
    """A line's channel total (the sum of its ``nf`` energies, in order) into
    ``total[q0:q0 + n2]``, and with ``keep`` its energies into ``en[:, :, i]``."""
    for j in range(n2):
        t[j] = e[0, j]
    for f in range(1, nf):
        for j in range(n2):
            t[j] += e[f, j]
    total[q0:q0 + n2] = t
    if keep:
        for f in range(nf):
            en[f // n, f % n, i, :] = e[f]


@njit(**_OPTS)
def energy_features_float(p, nr, n2, c, raw, opponent, raw_scale, x, total, en, keep):
    """Float energies and forest inputs of ``nr x n2`` pixels, a line at a time.

    ``p`` ``(nr, 2c+1, 2 nfs, n2)`` (C order): the Gabor products (signal: real parts
    ``0..c``, imaginary ``c+1..2c``; filter: ``gr`` of each fS, then ``gi``); ``x`` ``(>= n_own,
    nr * n2)`` float32 forest inputs out (feature-major: pixel ``(i, j)`` at column
    ``i * n2 + j``); ``total`` ``(nr * n2,)`` channel totals out;
    ``en`` ``(2c+1, nfs, nr, n2)`` energies out when ``keep``.  ``log2`` by
    :func:`log2_array` (the NumPy form's ``np.log2`` to a few ulp)."""
    n = p.shape[2] // 2
    nf = (2 * c + 1) * n
    tiny = 2.2250738585072014e-308
    e = np.empty((nf, n2))
    lg = np.empty((nf, n2))
    lt = np.empty(n2)
    t = np.empty(n2)
    ex = np.empty(nf * n2, np.int64)
    mt = np.empty(nf * n2, np.int64)
    e1 = e.reshape(nf * n2)
    lg1 = lg.reshape(nf * n2)
    for i in range(nr):
        for s in range(n):
            for j in range(n2):
                a = p[i, 0, s, j]
                b = p[i, 0, n + s, j]
                e[c * n + s, j] = a * a + b * b
            for k in range(c):
                for j in range(n2):
                    rr = p[i, 1 + k, s, j]
                    ri = p[i, 1 + k, n + s, j]
                    ir = p[i, c + 1 + k, s, j]
                    ii = p[i, c + 1 + k, n + s, j]
                    u = rr - ii
                    v = ri + ir
                    e[(c + 1 + k) * n + s, j] = u * u + v * v
                    u = rr + ii
                    v = ir - ri
                    e[(c - 1 - k) * n + s, j] = u * u + v * v
        q0 = i * n2
        _line_total(e, t, total, q0, n2, nf, keep, en, i, n)
        if raw:
            for f in range(nf):
                for j in range(n2):
                    x[f, q0 + j] = e[f, j] * raw_scale
        if opponent or not raw:
            for j in range(nf * n2):
                lg1[j] = max(e1[j], tiny)
            log2_array(lg1, lg1, ex, mt)
        if not raw:
            for j in range(n2):
                lt[j] = max(t[j], tiny)
            log2_array(lt, lt, ex, mt)
        # forest inputs, feature-major: each feature's line of pixels in one run
        if not raw:
            for f in range(nf):
                for j in range(n2):
                    x[f, q0 + j] = lg[f, j] - lt[j]
        if opponent:
            for k in range(c):
                for s in range(n):
                    a, b = (c + 1 + k) * n + s, (c - 1 - k) * n + s
                    for j in range(n2):
                        x[nf + k * n + s, q0 + j] = lg[a, j] - lg[b, j]


@njit(**_OPTS)
def _log2_code(v, mantissa, table):
    """:func:`~tauflow.model.fixedpoint.log2_fixed` of one integer-valued float64."""
    v = max(v, 1.0)
    m, e = math.frexp(v)                    # v = m * 2**e, m in [0.5, 1): leading one e - 1
    bits = math.floor((2.0 * m - 1.0) * (1 << mantissa))    # the next bits, truncated
    return table[((e - 1) << mantissa) + int(bits)]


@njit(**_OPTS)
def energy_features_fixed(p, nr, n2, c, raw, opponent, half, scale, s_lo, s_hi,
                          raw_scale, f_lo, f_hi, mantissa, table, x, total, en, keep):
    """Fixed-point energies and forest input codes of ``nr x n2`` pixels, a line at a
    time (``p`` ``(2 nfs, >= nr, 2c+1, >= n2)``, other layouts as
    :func:`energy_features_float`): each product checked integral, each of the four
    combinations rounded (``half``, ``scale``: the spatial shift) and saturated to
    ``s_lo..s_hi``, squared; features ``log2`` codes (``mantissa``, ``table``: the
    float-bit table of :mod:`~tauflow.model.stream`) or raw (``floor(E * raw_scale)``),
    saturated to ``f_lo..f_hi``.  Returns False if a product is not an integer."""
    n = p.shape[0] // 2
    nf = (2 * c + 1) * n
    e = np.empty((nf, n2))
    lg = np.empty((nf, n2), np.int64)
    t = np.empty(n2)
    lt = np.empty(n2, np.int64)
    for i in range(nr):
        for g in range(2 * n):
            for k in range(2 * c + 1):
                for j in range(n2):
                    w = p[g, i, k, j]
                    if np.floor(w) != w:
                        return False
        for s in range(n):
            for j in range(n2):
                a = _round_sat(p[s, i, 0, j], half, scale, s_lo, s_hi)
                b = _round_sat(p[n + s, i, 0, j], half, scale, s_lo, s_hi)
                e[c * n + s, j] = a * a + b * b
            for k in range(c):
                for j in range(n2):
                    rr = p[s, i, 1 + k, j]
                    ri = p[n + s, i, 1 + k, j]
                    ir = p[s, i, c + 1 + k, j]
                    ii = p[n + s, i, c + 1 + k, j]
                    u = _round_sat(rr - ii, half, scale, s_lo, s_hi)
                    v = _round_sat(ri + ir, half, scale, s_lo, s_hi)
                    e[(c + 1 + k) * n + s, j] = u * u + v * v
                    u = _round_sat(rr + ii, half, scale, s_lo, s_hi)
                    v = _round_sat(ir - ri, half, scale, s_lo, s_hi)
                    e[(c - 1 - k) * n + s, j] = u * u + v * v
        q0 = i * n2
        _line_total(e, t, total, q0, n2, nf, keep, en, i, n)
        if opponent or not raw:
            for f in range(nf):
                for j in range(n2):
                    lg[f, j] = _log2_code(e[f, j], mantissa, table)
        if raw:
            for f in range(nf):
                for j in range(n2):
                    x[f, q0 + j] = min(max(np.floor(e[f, j] * raw_scale), f_lo), f_hi)
        else:
            for j in range(n2):
                lt[j] = _log2_code(t[j], mantissa, table)
            for f in range(nf):
                for j in range(n2):
                    x[f, q0 + j] = min(max(lg[f, j] - lt[j], f_lo), f_hi)
        if opponent:
            for k in range(c):
                for s in range(n):
                    a, b = (c + 1 + k) * n + s, (c - 1 - k) * n + s
                    for j in range(n2):
                        x[nf + k * n + s, q0 + j] = min(max(lg[a, j] - lg[b, j], f_lo), f_hi)
    return True


@njit(**_OPTS)
def round_sat_checked(v, half, scale, lo, hi):
    """In place on a 3-D integer-valued float64 array: each element checked an exact
    integer, then :func:`_round_sat`.  Returns False at the first that is not."""
    for a in range(v.shape[0]):
        for b in range(v.shape[1]):
            for k in range(v.shape[2]):
                w = v[a, b, k]
                if np.floor(w) != w:
                    return False
                v[a, b, k] = _round_sat(w, half, scale, lo, hi)
    return True


#: Index type of the walk: unsigned, so that Numba leaves out the negative-index
#: wraparound (a compare and a select on every load of the walk's dependent chain)
_U = np.uint64


@njit(**_OPTS)
def _leaf(x, j, feat, thr, right, b):
    """Pre-order position (from ``b``, the tree's first node) of the leaf column ``j`` of
    ``x`` reaches: left (the next node) when ``x[feat, j] <= thr``, else ``right``.
    ``j``, ``b`` and the result are :data:`_U` (all indices here are non-negative)."""
    i = b
    f = feat[i]
    while f >= 0:
        if x[_U(f), j] <= thr[i]:
            i += _U(1)
        else:
            i = b + _U(right[i])
        f = feat[i]
    return i


@njit(**_OPTS)
def forest_walk(x, feat, thr, right, size, node):
    """``node[t, j]``: the pre-order position of the leaf tree ``t`` reaches for column
    ``j`` of ``x`` (float32 ``(features, n)``, C order: feature-major, one column a
    pixel).  Trees of ``size`` nodes each, flat: ``feat`` (-1 at a leaf), ``thr``
    (float32), ``right`` (the right child's position in its tree).  Tree after tree over
    all columns (neighbouring pixels take the same branches, which the branch predictor
    learns, and read the same cache lines)."""
    for t in range(node.shape[0]):
        b = _U(t * size)
        for j in range(x.shape[1]):
            node[t, j] = _leaf(x, _U(j), feat, thr, right, b) - b


@njit(**_OPTS)
def forest_sum(x, feat, thr, right, size, value, out):
    """``out[j] += value[leaf]`` over the trees in order (``value`` flat, in the trees'
    pre-order): :func:`forest_walk`'s leaves summed as they are reached."""
    for t in range(feat.shape[0] // size):
        b = _U(t * size)
        for j in range(x.shape[1]):
            out[j] += value[_leaf(x, _U(j), feat, thr, right, b)]


#: Columns per tile of :func:`forest_sum_heap`: a tile's forest inputs (100 features:
#: 100 kB) stay in the second-level cache while every tree walks them
HEAP_TILE = 256


@njit(**_OPTS)
def _heap_leaf(x, j, pf, pt, depth):
    """Heap position, less ``2**depth - 1``, of the leaf column ``j`` reaches in one tree
    of :func:`forest_sum_heap`."""
    i = _U(0)
    for _ in range(depth):
        i = _U(2) * i + _U(1) + _U(not (x[_U(pf[i]), j] <= pt[i]))
    return i - _U((1 << depth) - 1)


@njit(**_OPTS)
def forest_sum_heap(x, feat, thr, depth, value, out):
    """:func:`forest_sum` (the same leaves, summed in the same order) on the trees as
    complete binary trees of ``depth`` levels, walked without branches, eight columns
    side by side (eight independent chains of loads, none waiting on a mispredicted
    branch), tree after tree over tiles of :data:`HEAP_TILE` columns.

    ``feat``, ``thr`` ``(T, 2**depth - 1)``: tree ``t``'s node ``k`` (heap order: the
    children of ``k`` at ``2k + 1`` and ``2k + 2``) goes right when
    ``not x[feat, j] <= thr`` (a NaN feature goes right, as in :func:`_leaf`); below a
    leaf shallower than ``depth`` the nodes are padding whose subtrees all end in copies
    of that leaf.  ``value`` ``(T, 2**depth)``: the leaves, left to right."""
    n = x.shape[1]
    for a in range(0, n, HEAP_TILE):
        z = min(n, a + HEAP_TILE)
        for t in range(feat.shape[0]):
            pf, pt, pv = feat[t], thr[t], value[t]
            j = a
            while j + 8 <= z:          # eight scalars: Numba keeps them in registers
                i0 = i1 = i2 = i3 = i4 = i5 = i6 = i7 = _U(0)
                u = _U(j)
                for _ in range(depth):
                    i0 = _U(2) * i0 + _U(1) + _U(not (x[_U(pf[i0]), u] <= pt[i0]))
                    i1 = _U(2) * i1 + _U(1) + _U(not (x[_U(pf[i1]), u + _U(1)] <= pt[i1]))
                    i2 = _U(2) * i2 + _U(1) + _U(not (x[_U(pf[i2]), u + _U(2)] <= pt[i2]))
                    i3 = _U(2) * i3 + _U(1) + _U(not (x[_U(pf[i3]), u + _U(3)] <= pt[i3]))
                    i4 = _U(2) * i4 + _U(1) + _U(not (x[_U(pf[i4]), u + _U(4)] <= pt[i4]))
                    i5 = _U(2) * i5 + _U(1) + _U(not (x[_U(pf[i5]), u + _U(5)] <= pt[i5]))
                    i6 = _U(2) * i6 + _U(1) + _U(not (x[_U(pf[i6]), u + _U(6)] <= pt[i6]))
                    i7 = _U(2) * i7 + _U(1) + _U(not (x[_U(pf[i7]), u + _U(7)] <= pt[i7]))
                off = _U((1 << depth) - 1)
                out[u] += pv[i0 - off]
                out[u + _U(1)] += pv[i1 - off]
                out[u + _U(2)] += pv[i2 - off]
                out[u + _U(3)] += pv[i3 - off]
                out[u + _U(4)] += pv[i4 - off]
                out[u + _U(5)] += pv[i5 - off]
                out[u + _U(6)] += pv[i6 - off]
                out[u + _U(7)] += pv[i7 - off]
                j += 8
            while j < z:
                out[j] += pv[_heap_leaf(x, _U(j), pf, pt, depth)]
                j += 1
