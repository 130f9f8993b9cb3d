"""Stream payloads as Python values, packed and unpacked from the Amaranth layouts of
``rtl/layouts.py`` (never hand-written bit offsets).  No cocotb here: the pytest side
and the cocotb side both use it.

A beat is a nested ``dict`` (struct fields) / ``list`` (array elements) of Python ints;
:meth:`Codec.pack_columns` / :meth:`Codec.unpack_columns` convert whole streams to and
from numpy columns (one array per top-level field, arrays of arrays stacked).
"""

from __future__ import annotations

import numpy as np
from amaranth.hdl import Shape
from amaranth.lib import data

__all__ = ["Codec"]


class Codec:
    """Pack a beat (nested dicts / lists of ints) into the integer of a payload of
    ``layout``, and back.  Values are range-checked against each field's shape."""

    def __init__(self, layout):
        self.layout = layout
        self.width = Shape.cast(layout).width

    def pack(self, beat) -> int:
        return self._pack(self.layout, beat)

    def unpack(self, value: int):
        return self._unpack(self.layout, int(value))

    def pack_columns(self, **columns) -> list[int]:
        """Packed beats from one array per top-level field of a struct layout (length
        ``n``, or ``(n, ...)`` for array fields)."""
        names = [name for name, _ in self.layout]
        missing = set(names) - set(columns)
        if missing:
            raise KeyError(f"no column for fields {sorted(missing)}")
        cols = {k: np.asarray(columns[k]).tolist() for k in names}
        n = len(cols[names[0]])
        return [self.pack({k: cols[k][i] for k in names}) for i in range(n)]

    def unpack_columns(self, values) -> dict[str, np.ndarray]:
        """One int64 array per top-level field (``(n, ...)`` for array fields) of
        packed beats ``values``."""
        beats = [self.unpack(v) for v in values]
        return {name: np.array([b[name] for b in beats], dtype=np.int64)
                for name, _ in self.layout}

    @classmethod
    def _pack(cls, shape, v) -> int:
        if isinstance(shape, data.StructLayout):
            extra = set(v) - {name for name, _ in shape}
            if extra:
                raise KeyError(f"fields {sorted(extra)} not in {shape!r}")
            return sum(cls._pack(f.shape, v[name]) << f.offset for name, f in shape)
        if isinstance(shape, data.ArrayLayout):
            if len(v) != shape.length:
                raise ValueError(f"{len(v)} elements for {shape!r}")
            w = Shape.cast(shape.elem_shape).width
            return sum(cls._pack(shape.elem_shape, e) << (i * w) for i, e in enumerate(v))
        s = Shape.cast(shape)
        v = int(v)
        lo, hi = (-(1 << (s.width - 1)), (1 << (s.width - 1)) - 1) if s.signed else (
            0, (1 << s.width) - 1)
        if not lo <= v <= hi:
            raise ValueError(f"{v} does not fit {s}")
        return v & ((1 << s.width) - 1)

    @classmethod
    def _unpack(cls, shape, v: int):
        if isinstance(shape, data.StructLayout):
            return {name: cls._unpack(f.shape, (v >> f.offset) & ((1 << f.width) - 1))
                    for name, f in shape}
        if isinstance(shape, data.ArrayLayout):
            w = Shape.cast(shape.elem_shape).width
            return [cls._unpack(shape.elem_shape, (v >> (i * w)) & ((1 << w) - 1))
                    for i in range(shape.length)]
        s = Shape.cast(shape)
        return v - (1 << s.width) if s.signed and v >> (s.width - 1) else v
