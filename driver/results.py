"""The core's result stream as numpy arrays: what a DMA (e.g. a VDMA's S2MM channel)
writes to memory from ``m_axis``, one beat per pixel in raster order, decoded by the
beat layout :func:`tauflow.rtl.core.out_layout`."""

from __future__ import annotations

import numpy as np
from amaranth.hdl import Shape

from tauflow.model import fixed
from tauflow.model.config import Config
from tauflow.rtl.core import out_layout

__all__ = ["decode_results"]


def decode_results(buf, *, cfg: Config, debug: bool, width: int, height: int) -> dict:
    """Decode ``buf`` (bytes, or a uint8 array: whole frames of ``width`` x ``height``
    beats, each ``out_layout(cfg, debug).size // 8`` bytes, little endian) into arrays of
    shape ``(frames, height, width)``: ``ttc`` (the code), ``valid`` (bool), ``seconds``
    (:func:`~tauflow.model.fixed.ttc_from_code`: ``inf`` no collision, NaN invalid) and,
    with ``debug``, ``vx``, ``vy`` (flow codes, ``cfg.fx.flow``) and ``div_s``
    (``cfg.fx.div`` codes), signed.  Raises ``ValueError`` for a buffer that is not
    whole frames."""
    lay = out_layout(cfg, debug)
    nb = lay.size // 8
    raw = np.frombuffer(bytes(buf) if not isinstance(buf, np.ndarray) else buf.tobytes(),
                        np.uint8)
    per_frame = nb * width * height
    if raw.size % per_frame or raw.size == 0:
        raise ValueError(f"{raw.size} bytes are not whole frames of {width} x {height} "
                         f"beats of {nb} bytes")
    beats = raw.reshape(-1, nb)
    word = np.zeros(len(beats), np.uint64)
    for k in range(nb):
        word |= beats[:, k].astype(np.uint64) << np.uint64(8 * k)
    shape = (-1, height, width)
    out = {}
    for name, f in lay:
        if name == "pad":
            continue
        v = (word >> np.uint64(f.offset)) & np.uint64((1 << f.width) - 1)
        v = v.astype(np.int64)
        if Shape.cast(f.shape).signed:
            v = np.where(v >= 1 << (f.width - 1), v - (1 << f.width), v)
        out[name] = v.reshape(shape)
    out["valid"] = out["valid"].astype(bool)
    out["seconds"] = fixed.ttc_from_code(out["ttc"], cfg)
    return out
