"""The streaming form of the float and fixed-point models: one frame in, its result out.

:class:`Stream` (``model.stream()``; ``model.run`` uses one) keeps the state a camera
stream needs and does each input frame's work once:

* the frame's DoG, once, into a ring of the last ``nt`` DoG frames;
* the temporal Gabor of the window: one matrix product of the ring with the taps put in
  ring order (no window is copied or re-filtered);
* the spatial filters as *banded* matrix products: a 1-D FIR of ``L`` taps along an axis
  becomes, per block of ``B`` outputs, one product with a ``(B + L - 1) x B`` Toeplitz
  block (all filters of a bank side by side), at BLAS speed and ``(B + L - 1) / L``
  times the multiplications of the direct form, instead of the reference's full
  ``H x H`` and ``W x W`` matrices (8x and 6x the direct form's);
* each complex spatial filter as the four real products the hardware uses
  (``P_rr, P_ri, P_ir, P_ii`` give both signs of ``fT``), ``fT = 0`` without its zero
  imaginary part;
* features and the forest walk per block of rows, on ``jobs`` threads (BLAS, NumPy's
  large-array loops and the compiled kernels release the GIL), the forest by the
  compiled walk of :class:`~tauflow.model.forest.CompiledTrees` (``fast``; its leaves
  summed as they are reached) or scikit-learn's (:class:`~tauflow.model.forest.SklearnTrees`);
* (``fast``, the default) each block's energies, features and the fixed model's
  roundings in one compiled pass per pixel (:mod:`~tauflow.model.kernels`); for the
  float model also the spatial filters *before* the temporal one (they are linear, act
  on other axes and commute exactly, zero padding included): each input frame's Gauss
  and Gabor bank once, into a ring of its ``2 nfs`` Gabor products, and per output frame
  only the temporal Gabor of that ring, one product per ``LINES`` lines.  The fixed
  model keeps the hardware's order (its roundings do not commute) and stays
  bit-identical to the NumPy form; the float model differs from it at rounding level
  (summation order, ``log2`` to two ulp).  Gauss first (``Formats.gauss_first``), the
  fixed model's rings hold each channel's Gauss of the DoG frames (rounded to
  ``gauss_dog``) and its temporal outputs go straight to the Gabor pass.
  ``fast=False`` is the previous NumPy stream, kept as the baseline of ``tauflow
  bench`` and a reference of ``tests/test_model_stream.py``.

The fixed-point stream computes exactly what :mod:`~tauflow.model.fixed`'s stage
functions compute: every product is of integers held in float64, every accumulator
below ``2**47`` (:func:`~tauflow.model.fixed.bounds`), so every sum is exact in any
order; each filter output is checked integral (:func:`_integral`, as
:func:`~tauflow.model.fixedpoint.to_int` does), then rounded half up and saturated in
float64 (exact on integers below ``2**53``).  The float stream differs from the
reference only by the order of floating-point additions (and ``|z|^2`` formed as
``re^2 + im^2``, not ``abs(z)**2``).  ``tests/test_model_stream.py``
holds both to the direct (reference) path: equal for the fixed model, within 1e-9 for
the float model, from the first window of a stream and after :meth:`Stream.reset`.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache

import numpy as np

from .config import Config, Fmt
from .fixedpoint import log2_table, saturate, shift_add
from .forest import SklearnTrees

__all__ = ["Stream", "band_matrix", "filter_last", "filter_first", "log2_fixed_f64",
           "BLOCK"]

#: Outputs per Toeplitz block (rows for filters along the first axis, columns along the
#: last); 24 against 41 taps: 1.56x the direct multiplications, large enough products.
BLOCK = 24


def _blocks(n: int, b: int) -> int:
    return -(-n // b)


def band_matrix(taps, b: int) -> np.ndarray:
    """``(K, b, F)``, ``K = b + L - 1``: ``M[m, j, f] = taps[f][j + 2r - m]`` (zero where
    that is no tap), ``r = L // 2``.  With ``xp[i] = x[i - r]`` (``x`` zero-padded by
    ``r``), ``sum_m xp[n0 + m] M[m, j, f] = sum_k taps[f][k] x[n0 + j - (k - r)]``: the
    convolution of :func:`~tauflow.model.energy.conv_matrix` at output ``n0 + j``."""
    taps = np.atleast_2d(np.asarray(taps, dtype=np.float64))
    f, L = taps.shape
    r = L // 2
    k = b + L - 1
    q = np.arange(b)[None, :] + 2 * r - np.arange(k)[:, None]
    ok = (q >= 0) & (q < L)
    m = np.zeros((k, b, f))
    m[ok] = taps[:, q[ok]].T
    return m


def filter_last(xp: np.ndarray, m: np.ndarray, out: np.ndarray) -> np.ndarray:
    """FIR bank along the last axis: ``xp`` ``(R, nb * b + L - 1)`` (zero-padded by
    ``r`` on the left, to the block multiple and ``r`` more on the right), ``m`` from
    :func:`band_matrix`; ``out`` ``(R, nb, b * F)``: output ``j * b + i`` of filter
    ``f`` at ``out[:, j, i * F + f]``."""
    k, b, f = m.shape
    m2 = m.reshape(k, b * f)
    for j in range(out.shape[1]):
        np.matmul(xp[:, j * b: j * b + k], m2, out=out[:, j])
    return out


def filter_first(xp: np.ndarray, m: np.ndarray, out: np.ndarray, blocks=None) -> np.ndarray:
    """FIR bank along the first axis: ``xp`` ``(nb * b + L - 1, C)`` padded as in
    :func:`filter_last`; ``out`` ``(nb, F * b, C)``: output row ``j * b + i`` of filter
    ``f`` at ``out[j, f * b + i]``.  ``blocks``: only these blocks."""
    k, b, f = m.shape
    ml = _left(m)
    for j in range(out.shape[0]) if blocks is None else blocks:
        np.matmul(ml, xp[j * b: j * b + k], out=out[j])
    return out


def _left(m: np.ndarray) -> np.ndarray:
    k, b, f = m.shape
    return np.ascontiguousarray(m.transpose(2, 1, 0).reshape(f * b, k))


_scratch = threading.local()

#: Lines per temporal product of the commuted float form: its outputs (about 350 kB a
#: line at 320 pixels) stay in the cache for the kernel that reads them (measured 4%
#: faster than a whole block of ``BLOCK`` lines, in ``make bench``'s frames).
LINES = 8


def _buf(name: str, shape, dtype=np.float64) -> np.ndarray:
    """A per-thread scratch array of ``shape`` and ``dtype``, reused from call to call."""
    n = int(np.prod(shape))
    b = getattr(_scratch, name, None)
    if b is None or b.size < n:
        b = np.empty(n, dtype)
        setattr(_scratch, name, b)
    return b[:n].reshape(shape)


def _integral(v: np.ndarray) -> np.ndarray:
    """``v`` unchanged after checking every element is an exact integer (an exact
    float64 product of integers), as :func:`~tauflow.model.fixedpoint.to_int` does
    (into per-thread scratch buffers: two passes, no allocation)."""
    n = v.size
    buf = getattr(_scratch, "buf", None)
    if buf is None or buf.size < n:
        buf = _scratch.buf = np.empty(n)
        _scratch.eq = np.empty(n, bool)
    f = buf[:n].reshape(v.shape)
    eq = _scratch.eq[:n].reshape(v.shape)
    np.floor(v, out=f)
    if not np.equal(f, v, out=eq).all():
        raise ArithmeticError("a product that should be an exact integer is not")
    return v


def _round_sat(v: np.ndarray, s: int, fmt: Fmt) -> np.ndarray:
    """In place: :func:`~tauflow.model.fixedpoint.round_shift` then ``saturate``, on
    integer-valued float64 (exact below ``2**53``: a power-of-two scale and a floor)."""
    if s > 0:
        v += 2.0 ** (s - 1)
        v *= 2.0 ** -s
        np.floor(v, out=v)
    elif s < 0:
        v *= 2.0 ** -s
    np.clip(v, fmt.min, fmt.max, out=v)
    return v


@lru_cache(maxsize=8)
def _log2_bits_table(mantissa: int, frac: int) -> np.ndarray:
    t = log2_table(mantissa, frac)
    e = np.arange(53, dtype=np.int64)
    return ((e[:, None] << frac) + t[None, :]).ravel()


def log2_fixed_f64(x: np.ndarray, mantissa: int, frac: int) -> np.ndarray:
    """:func:`~tauflow.model.fixedpoint.log2_fixed` of integer-valued float64 codes
    below ``2**52``, read from the float's bits: its exponent is the leading-one
    position and the top ``mantissa`` bits of its fraction are the bits after the
    leading one, truncated (both exact: an integer below ``2**53`` is exact in float64)."""
    b = np.maximum(x, 1.0).view(np.int64) >> (52 - mantissa)
    b -= 1023 << mantissa
    return _log2_bits_table(mantissa, frac)[b]


def _jobs(jobs) -> int:
    """``jobs``, or by default the cores (at most 2) within the BLAS thread limit in
    force: 1 in a joblib worker process, which shares the cores with its siblings."""
    if jobs is not None:
        return max(1, int(jobs))
    from threadpoolctl import threadpool_info
    limits = [i["num_threads"] for i in threadpool_info() if i.get("user_api") == "blas"]
    return max(1, min([2, os.cpu_count() or 1, *limits]))


class _Blas1:
    """Context: BLAS on one thread while our own threads share the cores."""

    _ctl = None

    def __enter__(self):
        if _Blas1._ctl is None:
            from threadpoolctl import ThreadpoolController
            _Blas1._ctl = ThreadpoolController()
        self._lim = _Blas1._ctl.limit(limits=1, user_api="blas")
        return self

    def __exit__(self, *exc):
        self._lim.restore_original_limits()
        return False


class _Channel:
    """One channel's spatial stage: Gauss along the last axis of its temporal signals,
    then the Gabor bank along the first.  The vertical channel sees the frame as it is
    (``(h, S, w)``: Gauss(x), Gabor(y)); the horizontal one sees it transposed
    (``(w, S, h)``: Gauss(y), Gabor(x)), so that both Gabor banks are products from the
    left, whose outputs run along whole lines."""

    def __init__(self, eng, n1: int, n2: int):
        b, L, S = BLOCK, eng.cfg.ns, eng.S
        self.eng, self.n1, self.n2 = eng, n1, n2
        self.r = r = L // 2
        self.nb1, self.nb2 = _blocks(n1, b), _blocks(n2, b)
        if eng.commute:
            nf2 = 2 * eng.nfs
            #: the DoG frame, padded along the Gauss axis; its Gauss outputs, padded along
            #: the Gabor axis; the Gabor products of a frame
            self.fpad = np.zeros((n1, self.nb2 * b + L - 1))
            self.gpad = np.zeros((self.nb1 * b + L - 1, self.nb2 * b))
            self.q = np.empty((self.nb1, nf2 * b, self.nb2 * b))
            #: ring of the last ``nt`` frames' Gabor products: (line, slot, filter, pixel)
            self.ring = np.zeros((n1, eng.nt, nf2, n2))
        else:
            if eng.gauss_first:
                #: a DoG frame, padded along the Gauss axis (its Gauss goes to the ring)
                self.dpad = np.zeros((n1, self.nb2 * b + L - 1))
                self.dg = np.empty((n1, self.nb2, b))
            else:
                #: temporal signals, padded along the Gauss axis
                self.t = np.zeros((n1, S, self.nb2 * b + L - 1))
            #: Gauss outputs (Gauss first: the temporal outputs), padded along the Gabor
            #: axis
            self.mid = np.zeros((self.nb1 * b + L - 1, S, self.nb2 * b))
        #: this channel's forest inputs, feature-major (the compiled kernels' layout):
        #: kept for the NumPy form and, crossed, for the crossed pass; else the compiled
        #: kernels write each block's into per-thread scratch
        self.feat = (np.empty((eng.own, n1, n2), np.float32)
                     if not eng.fast or eng.cfg.cross_channel else None)
        self.speed = np.empty((n1, n2), np.int64 if eng.fixed else np.float64)
        self.ok = np.empty((n1, n2), bool)
        #: the energies of the last window, when the stream keeps them
        self.energy = np.empty((2 * eng.c + 1, eng.nfs, n1, n2)) if eng.keep else None

    def spatial_frame(self, d: np.ndarray, slot: int) -> None:
        """Commuted float form: the Gauss and Gabor bank of one DoG frame ``d``
        (``(n1, n2)``, as this channel sees it) into ring slot ``slot``."""
        b, e, r = BLOCK, self.eng, self.r
        n1, n2 = self.n1, self.n2
        self.fpad[:, r:r + n2] = d
        out = self.gpad[r:r + n1].reshape(n1, self.nb2, b)
        filter_last(self.fpad, e.mg, out)
        k = b + 2 * r
        for j in range(self.nb1):
            np.matmul(e.mgbl, self.gpad[j * b: j * b + k], out=self.q[j])
        q = self.q.reshape(self.nb1, 2 * e.nfs, b, -1).transpose(0, 2, 1, 3)
        self.ring[:, slot] = q.reshape(self.nb1 * b, 2 * e.nfs, -1)[:n1, :, :n2]

    def commuted_block(self, j: int) -> None:
        """Commuted float form: lines ``j * BLOCK ..``: the temporal Gabor of the ring's
        Gabor products (``LINES`` lines a product), then :meth:`gabor_block`'s energies,
        features and speed."""
        b, e = BLOCK, self.eng
        r0, r1 = j * b, min(self.n1, j * b + b)
        nf2 = 2 * e.nfs
        for a in range(r0, r1, LINES):
            z = min(r1, a + LINES)
            p = _buf("temporal", (z - a, e.S, nf2 * self.n2))
            np.matmul(e.perm, self.ring[a:z].reshape(z - a, e.nt, -1), out=p)
            self._gabor_kernel(p.reshape(z - a, e.S, nf2, self.n2), a, z)

    def interior(self) -> np.ndarray:
        return self.t[:, :, self.r:self.r + self.n2]

    def gauss_dog(self, d: np.ndarray) -> np.ndarray:
        """Gauss first (``Formats.gauss_first``): the Gauss of one DoG frame ``d`` (as
        this channel sees it) along its last axis, in ``gauss_dog`` codes ``(n1, n2)``."""
        e, r = self.eng, self.r
        self.dpad[:, r:r + self.n2] = d
        filter_last(self.dpad, e.mg, self.dg)
        v = self.dg.reshape(self.n1, -1)[:, :self.n2]
        return _round_sat(_integral(v.copy()), e.sh["gauss_dog"], e.cfg.fx.gauss_dog)

    def gauss_block(self, j: int) -> None:
        b, e = BLOCK, self.eng
        r0, r1 = j * b, min(self.n1, j * b + b)
        out = self.mid[self.r + r0: self.r + r1].reshape((r1 - r0) * e.S, self.nb2, b)
        filter_last(self.t[r0:r1].reshape(-1, self.t.shape[2]), e.mg, out)
        if e.fixed:
            e.round_sat(out, "spatial_mid")

    def gabor_block(self, j: int) -> None:
        """Gabor bank, energies, features (and, unless the channels are crossed, speed)
        of lines ``j * BLOCK ..``."""
        b, e = BLOCK, self.eng
        c, n, S = e.c, e.nfs, e.S
        r0, r1 = j * b, min(self.n1, j * b + b)
        nr, n2 = r1 - r0, self.n2
        p = np.empty((2 * n * b, self.mid.shape[1] * self.mid.shape[2]))
        np.matmul(e.mgbl, self.mid[r0: r0 + b + 2 * self.r].reshape(b + 2 * self.r, -1), out=p)
        if e.fast:
            self._gabor_kernel(p.reshape(2 * n, b, S, -1), r0, r1)
            return
        if e.fixed:
            _integral(p)
        p = p.reshape(2 * n, b, S, -1)
        en = np.empty((2 * c + 1, n, nr, n2))
        e.energies(p[:, :nr, :, :n2], en)
        if self.energy is not None:
            self.energy[:, :, r0:r1] = en
        en = en.reshape(e.nf, -1)
        x = self.feat[:, r0:r1].reshape(e.own, -1)
        total = e.features(en, x)
        self.ok[r0:r1] = (total >= e.thr).reshape(nr, n2)
        if not e.cfg.cross_channel:
            self.speed[r0:r1] = e.speed(x, en).reshape(nr, n2)

    def _gabor_kernel(self, p: np.ndarray, r0: int, r1: int) -> None:
        """:meth:`gabor_block` after the Gabor products ``p`` by the compiled kernels."""
        e, n2, nr = self.eng, self.n2, r1 - r0
        x = _buf("features", (e.own, nr * n2), np.float32)
        total = np.empty(nr * n2)
        keep = self.energy is not None or e.model.method == "voting"
        en = (self.energy[:, :, r0:r1] if self.energy is not None else
              np.empty((2 * e.c + 1, e.nfs, nr, n2)) if keep else _NO_ENERGY)
        e.kernel(p, nr, n2, x, total, en, keep)
        self.ok[r0:r1] = (total >= e.thr).reshape(nr, n2)
        if e.cfg.cross_channel:
            self.feat[:, r0:r1] = x.reshape(e.own, nr, n2)
        else:
            self.speed[r0:r1] = e.speed(x, en.reshape(e.nf, -1) if keep else None
                                        ).reshape(nr, n2)


_NO_ENERGY = np.empty((1, 1, 1, 1))


class _Engine:
    """Buffers and filter matrices of one model for one frame size."""

    def __init__(self, model, shape, keep: bool = False, fast: bool = True):
        cfg: Config = model.cfg
        self.model, self.cfg, self.keep, self.fast = model, cfg, keep, fast
        self.fixed = bool(model.is_fixed)
        #: float model, fast: the spatial filters before the temporal one (they commute)
        self.commute = fast and not self.fixed
        #: fixed model in the Gauss-first order: each channel's ring holds its Gauss of
        #: the DoG frames, and its temporal outputs are the Gabor pass's inputs
        self.gauss_first = self.fixed and cfg.fx.gauss_first
        self.h, self.w = h, w = shape
        b = BLOCK
        c = cfg.ft_count
        self.c, self.nfs, self.nt = c, len(cfg.fs), cfg.nt
        self.S = 2 * c + 1                                # real signals: re 0..c, im 1..c
        self.nf = cfg.n_features
        self.own = cfg.n_inputs // (2 if cfg.cross_channel else 1)
        tp = model.stream_taps()
        dog_taps, gauss, gr, gi = tp["dog"], tp["gauss"], tp["gabor_re"], tp["gabor_im"]
        # window order (oldest first): the taps reversed (y[n] = sum h[k] x[n - k])
        wre, wim = tp["temporal_re"][:, ::-1], tp["temporal_im"][:, ::-1]
        self.thr = tp["threshold"]
        self.sh = tp.get("shifts")
        if self.fixed and cfg.fx.feature.width > 25:
            raise ValueError("feature words beyond 25 bits are not exact in float32")
        if model.method == "forest":   # built here, not by two threads at once
            trees = model.qforest if self.fixed else model.forest
            trees.compiled() if fast else SklearnTrees.of(trees)
        # Window taps, rows = the S real signals, columns = window index (oldest first).
        self.wwin = np.ascontiguousarray(np.vstack([wre, wim[1:]]), dtype=np.float64)
        # --- DoG: vertical g1, g2 then horizontal --------------------------------------
        ld = cfg.dog_size
        self.rd = rd = ld // 2
        self.nbh_d, self.nbw_d = _blocks(h, b), _blocks(w, b)
        self.md_v = band_matrix(np.stack(dog_taps), b)
        self.md_h = [band_matrix(t, b) for t in dog_taps]
        self.dpad = np.zeros((self.nbh_d * b + ld - 1, w))
        self.dmid = np.zeros((2, h, self.nbw_d * b + ld - 1))
        self.dv = np.empty((self.nbh_d, 2 * b, w))
        self.dh = np.empty((2, h, self.nbw_d, b))
        # --- rings of DoG frames, as the frame and transposed --------------------------------
        if not self.commute:
            self.ring = np.zeros((h, self.nt, w))
            self.ring_t = np.zeros((w, self.nt, h))
        self.count = 0
        # --- spatial ---------------------------------------------------------------------
        self.mg = band_matrix(gauss, b)                            # (K, b, 1)
        self.mgbl = _left(band_matrix(np.concatenate([gr, gi]), b))  # gr_s, then gi_s
        if fast:
            self._kernels()
        self.vert = _Channel(self, h, w)
        self.horiz = _Channel(self, w, h)
        self.inside = None

    def _kernels(self) -> None:
        """The compiled kernels (:mod:`~tauflow.model.kernels`) with this model's
        constants bound: ``self.kernel`` (energies and features of a block),
        ``self._rs`` (each stage's rounding: half, scale, saturation bounds)."""
        from . import kernels
        cfg = self.cfg
        raw, opp = cfg.feature == "raw", bool(cfg.opponent)
        if not self.fixed:
            from .energy import RAW_SCALE

            def kernel(p, nr, n2, x, total, en, keep):
                kernels.energy_features_float(p, nr, n2, self.c, raw, opp, RAW_SCALE,
                                              x, total, en, keep)
            self.kernel = kernel
            return
        fx = cfg.fx
        self._rs = {}
        for stage, fmt in self.stage_formats().items():
            s = self.sh[stage]
            self._rs[stage] = (2.0 ** (s - 1) if s > 0 else 0.0, 2.0 ** -s,
                               float(fmt.min), float(fmt.max))
        table = _log2_bits_table(fx.log_mantissa, fx.log_frac)
        sp = self._rs["spatial"]
        raw_scale = 2.0 ** -fx.raw_shift if raw else 1.0

        def kernel(p, nr, n2, x, total, en, keep):
            if not kernels.energy_features_fixed(
                    p, nr, n2, self.c, raw, opp, *sp, raw_scale, fx.feature.min,
                    fx.feature.max, fx.log_mantissa, table, x, total, en, keep):
                raise ArithmeticError("a product that should be an exact integer is not")
        self.kernel = kernel

    def stage_formats(self) -> dict:
        """The output word of each stage :meth:`round_sat` rounds (the fixed model's)."""
        fx = self.cfg.fx
        f = {"temporal": fx.temporal_word, "spatial": fx.spatial}
        if not fx.gauss_first:
            f["spatial_mid"] = fx.spatial_mid
        return f

    def round_sat(self, v: np.ndarray, stage: str) -> None:
        """In place: check ``v`` integral, then round and saturate it as ``stage``'s
        output (:func:`_integral`, :func:`_round_sat`; compiled when ``fast``)."""
        if not self.fast:
            _round_sat(_integral(v), self.sh[stage], self.stage_formats()[stage])
            return
        from .kernels import round_sat_checked
        if not round_sat_checked(v.reshape(v.shape[0], v.shape[1], -1), *self._rs[stage]):
            raise ArithmeticError("a product that should be an exact integer is not")

    # --- per frame -----------------------------------------------------------------------
    def dog(self, frame: np.ndarray) -> np.ndarray:
        h, w, rd = self.h, self.w, self.rd
        if self.fixed:
            self.dpad[rd:rd + h] = frame
        else:
            np.divide(frame, 255.0, out=self.dpad[rd:rd + h])
        filter_first(self.dpad, self.md_v, self.dv)
        b = BLOCK
        v = self.dv.reshape(self.nbh_d, 2, b, w).transpose(1, 0, 2, 3).reshape(2, -1, w)[:, :h]
        if self.fixed:
            _round_sat(_integral(v), self.sh["dog_mid"], self.cfg.fx.dog_mid)
        self.dmid[:, :, rd:rd + w] = v
        for g in (0, 1):
            filter_last(self.dmid[g], self.md_h[g], self.dh[g].reshape(h, self.nbw_d, b))
        hh = self.dh.reshape(2, h, -1)[:, :, :w]
        d = hh[0] - hh[1]
        if self.fixed:
            _integral(hh)
            _round_sat(d, self.sh["dog"], self.cfg.fx.dog)
        return d

    def push(self, frame, pool=None) -> None:
        """The frame's DoG into the rings (commuted form: its spatial filters' outputs)."""
        d = self.dog(frame)
        q = self.count % self.nt
        if self.commute:
            tasks = ((self.vert, d), (self.horiz, d.T))
            if pool is None:
                for ch, x in tasks:
                    ch.spatial_frame(x, q)
            else:
                list(pool.map(lambda t: t[0].spatial_frame(t[1], q), tasks))
        elif self.gauss_first:
            self.ring[:, q] = self.vert.gauss_dog(d)
            self.ring_t[:, q] = self.horiz.gauss_dog(d.T)
        else:
            self.ring[:, q] = d
            self.ring_t[:, q] = d.T
        self.count += 1

    def temporal(self) -> None:
        """Temporal Gabor of the rings' window: each channel's S real signals (Gauss
        first, into the Gabor pass's input)."""
        nt, n = self.nt, self.count
        perm = self.wwin[:, (np.arange(nt) - n) % nt]     # column q: ring slot q
        for ring, ch in ((self.ring, self.vert), (self.ring_t, self.horiz)):
            if self.gauss_first:
                t = np.matmul(perm, ring)
                self.round_sat(t, "temporal")
                ch.mid[ch.r:ch.r + ch.n1, :, :ch.n2] = t
                continue
            t = ch.interior()
            np.matmul(perm, ring, out=t)
            if self.fixed:
                self.round_sat(t, "temporal")

    def energies(self, p: np.ndarray, e: np.ndarray) -> None:
        """Energies ``e`` ``(2c+1, nfs, rows, n2)`` (feature-major) from the products
        ``p`` ``(2 nfs, rows, S, n2)`` (filter ``gr`` then ``gi`` of each fS; signal)."""
        c, n = self.c, self.nfs

        def sig(k, s):                                    # (c or 1, nfs, rows, n2)
            return p[k:k + n, :, s].transpose(2, 0, 1, 3) if isinstance(s, slice) else p[k:k + n, :, s]

        rr, ri = sig(0, slice(1, c + 1)), sig(n, slice(1, c + 1))
        ir, ii = sig(0, slice(c + 1, None)), sig(n, slice(c + 1, None))
        if self.fixed:
            fx, sh = self.cfg.fx, self.sh["spatial"]

            def sq(v):
                return np.square(_round_sat(v, sh, fx.spatial), out=v)
        else:
            def sq(v):
                return np.square(v, out=v)
        for out, a, op, b_, c_, op2, d_ in ((e[c + 1:], rr, np.subtract, ii, ri, np.add, ir),
                                            (e[c - 1::-1], rr, np.add, ii, ir, np.subtract, ri)):
            sq(op(a, b_, out=out))
            out += sq(op2(c_, d_))
        z = e[c]                                          # fT = 0: no imaginary part
        np.copyto(z, sig(0, 0))
        sq(z)
        z += sq(sig(n, 0).copy())

    def features(self, e: np.ndarray, x: np.ndarray) -> np.ndarray:
        """One channel's own forest inputs into ``x`` ``(n_own, n)`` (float32) from
        energies ``e`` ``(n_features, n)``; returns the channel totals."""
        cfg, nf = self.cfg, self.nf
        c, n = self.c, self.nfs
        total = e.sum(axis=0)
        if self.fixed:
            fx = cfg.fx
            lo, hi = fx.feature.min, fx.feature.max
            log = log2_fixed_f64(e, fx.log_mantissa, fx.log_frac)
            if cfg.feature == "normalized":
                log_t = log2_fixed_f64(total, fx.log_mantissa, fx.log_frac)
                np.clip(np.subtract(log, log_t[None]), lo, hi, out=x[:nf], casting="unsafe")
            else:
                np.clip(np.floor(e * 2.0 ** -fx.raw_shift), lo, hi, out=x[:nf],
                        casting="unsafe")
            if cfg.opponent:
                lg = log.reshape(2 * c + 1, n, -1)
                np.clip((lg[c + 1:] - lg[c - 1::-1]).reshape(c * n, -1), lo, hi,
                        out=x[nf:nf + c * n], casting="unsafe")
            return total
        from .energy import RAW_SCALE
        tiny = np.finfo(np.float64).tiny
        log = None
        if cfg.feature == "normalized" or cfg.opponent:
            log = np.log2(np.maximum(e, tiny))
        if cfg.feature == "normalized":
            np.subtract(log, np.log2(np.maximum(total, tiny))[None], out=x[:nf],
                        casting="same_kind")
        else:
            np.multiply(e, RAW_SCALE, out=x[:nf], casting="same_kind")
        if cfg.opponent:
            lg = log.reshape(2 * c + 1, n, -1)
            np.subtract(lg[c + 1:], lg[c - 1::-1], out=x[nf:nf + c * n].reshape(c, n, -1),
                        casting="same_kind")
        return total

    def speed(self, x: np.ndarray, e: np.ndarray):
        """Speeds (codes for the fixed model) of the columns of ``x`` ``(n_inputs, n)``
        (feature-major; ``e``: energies ``(n_features, n)``, for voting)."""
        m = self.model
        if self.fixed:
            qf = m.qforest
            if self.fast:
                total = qf.compiled().leaf_sum(x, qf.leaf, by_feature=True)
            else:
                node = SklearnTrees.of(qf).apply(x.T)
                total = qf.leaf[np.arange(qf.n_trees)[:, None], node].sum(axis=0)
            return saturate(shift_add(total, m._terms), self.cfg.fx.flow)
        if m.method == "voting":
            return m.vote(e.T)
        f = m.forest
        if self.fast:
            return f.predict_fast(x, by_feature=True)
        node = SklearnTrees.of(f).apply(x.T)
        return f.value[np.arange(f.n_trees)[:, None], node].mean(axis=0)

    def crossed_block(self, ch: "_Channel", other: "_Channel", j: int) -> None:
        """Speed of lines ``j * BLOCK ..`` of ``ch`` from both channels' features."""
        b = BLOCK
        r0, r1 = j * b, min(ch.n1, j * b + b)
        x = np.concatenate([ch.feat[:, r0:r1], other.feat[:, :, r0:r1].transpose(0, 2, 1)])
        ch.speed[r0:r1] = self.speed(x.reshape(x.shape[0], -1), None).reshape(r1 - r0, -1)

    def flow(self, pool):
        """``(vx, vy, valid_x, valid_y)`` of the rings' window (codes for the fixed model)."""
        v, hz = self.vert, self.horiz
        run = (lambda f, it: [f(a) for a in it]) if pool is None else (
            lambda f, it: list(pool.map(f, it)))
        tasks = [(ch, j) for ch in (v, hz) for j in range(ch.nb1)]
        if self.commute:
            nt = self.nt
            self.perm = np.ascontiguousarray(self.wwin[:, (np.arange(nt) - self.count) % nt])
            run(lambda t: t[0].commuted_block(t[1]), tasks)
        else:
            self.temporal()
            if not self.gauss_first:
                run(lambda t: t[0].gauss_block(t[1]), tasks)
            run(lambda t: t[0].gabor_block(t[1]), tasks)
        if self.cfg.cross_channel:
            run(lambda t: self.crossed_block(t[0], hz if t[0] is v else v, t[1]), tasks)
        if self.inside is None:
            self.inside = self.model.inside((self.h, self.w))
        return (hz.speed.T.copy(), v.speed.copy(), hz.ok.T & self.inside, v.ok & self.inside)


class Stream:
    """A camera stream through ``model`` (:class:`~tauflow.model.pipeline.FloatModel` or
    :class:`~tauflow.model.fixed.FixedModel`): :meth:`push` one frame, get the
    :class:`~tauflow.model.pipeline.FrameResult` of the window it completes (``None``
    for the first ``nt - 1`` frames, or when ``compute`` is false).  ``frame`` of a
    result counts frames since the start or the last :meth:`reset`.  ``jobs``: threads
    (default: up to 2, the cores of the machine, 1 inside a joblib worker).
    """

    def __init__(self, model, jobs: int | None = None, keep_energies: bool = False,
                 fast: bool = True):
        self.model = model
        self.jobs = _jobs(jobs)
        self.keep = keep_energies
        self.fast = fast
        self._engine = None
        self._pool = None

    def energies(self):
        """``(ex, ey)``, each ``(n_features, H, W)``: the last window's energies (as
        ``model.energies`` gives them), when made with ``keep_energies``."""
        e = self._engine
        if e is None or not self.keep or e.count < e.nt:
            raise ValueError("no energies kept (keep_energies, and a full window, needed)")
        ex = e.horiz.energy.reshape(e.nf, e.w, e.h).transpose(0, 2, 1)
        return ex, e.vert.energy.reshape(e.nf, e.h, e.w)

    @property
    def count(self) -> int:
        return 0 if self._engine is None else self._engine.count

    def reset(self) -> None:
        """Forget the frames seen: the next frame starts a new sequence (any size)."""
        self._engine = None

    def push(self, frame, compute: bool = True):
        frame = np.asarray(frame)
        if frame.ndim != 2:
            raise ValueError(f"a frame is a 2-D gray image, got shape {frame.shape}")
        e = self._engine
        if e is None or e.cfg is not self.model.cfg or (e.h, e.w) != frame.shape:
            e = self._engine = _Engine(self.model, frame.shape, self.keep, self.fast)
        if self.jobs > 1 and self._pool is None:
            self._pool = ThreadPoolExecutor(self.jobs, thread_name_prefix="tauflow-stream")
        # The products are many and small: BLAS's own threads cost more than they give
        # (measured), so BLAS runs on one thread and the row blocks on ``jobs``.
        pool = self._pool if self.jobs > 1 else None
        with _Blas1():
            e.push(frame, pool)
            if e.count < e.nt or not compute:
                return None
            res = e.flow(pool)
        index = e.count - 1
        m = self.model
        if e.fixed:
            return m.from_codes(index, *res)
        return m.from_flow(index, *res)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
