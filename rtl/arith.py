"""Arithmetic helpers shared by the stages: the model's rounding and saturation rules
(:func:`tauflow.model.fixedpoint.round_shift`, :func:`~tauflow.model.fixedpoint.saturate`)
as Amaranth expressions, a registered adder tree and a register delay line.

These build logic inside a caller's module; they are not components.
"""

from __future__ import annotations

from amaranth.hdl import Mux, Shape, Signal, Value, signed, unsigned
from amaranth.lib import data

from tauflow.model.config import Fmt
from tauflow.model.fixedpoint import bits_for

__all__ = ["round_shift", "saturate", "sum_shape", "sum_layout", "sum_tree", "delay",
           "interval"]


def round_shift(value, s: int):
    """``value / 2**s`` rounded half up: ``(value + 2**(s-1)) >> s`` (arithmetic shift)."""
    value = Value.cast(value)
    if s <= 0:
        return value << -s
    return (value + (1 << (s - 1))) >> s


def saturate(value, fmt: Fmt):
    """Clamp ``value`` into ``fmt``'s code range; assign to a signal of that format."""
    value = Value.cast(value)
    return Mux(value < fmt.min, fmt.min, Mux(value > fmt.max, fmt.max, value))


def interval(shape) -> tuple[int, int]:
    """Smallest and largest value of an Amaranth shape."""
    shape = Shape.cast(shape)
    if shape.signed:
        return -(1 << (shape.width - 1)), (1 << (shape.width - 1)) - 1
    return 0, (1 << shape.width) - 1


def sum_shape(shape, n: int) -> Shape:
    """Exact shape of a sum of ``n`` values of ``shape``."""
    lo, hi = interval(shape)
    s = Shape.cast(shape)
    width = bits_for(n * lo, n * hi)
    return signed(width) if s.signed else unsigned(width)


def sum_layout(elem: data.StructLayout, n: int) -> data.StructLayout:
    """``elem`` with each field widened to hold a sum of ``n`` of its values
    (:func:`sum_shape`)."""
    return data.StructLayout({name: sum_shape(f.shape, n) for name, f in elem})


def sum_tree(m, values, *, domain: str = "sync", name: str = "sum"):
    """Pairwise adder tree with a register after every level.

    Returns ``(result, levels)``: ``result`` is the sum of ``values`` ``levels`` cycles
    later (``levels = ceil(log2(len(values)))``; a single value is returned as is, 0
    levels).
    """
    level = [Value.cast(v) for v in values]
    depth = 0
    while len(level) > 1:
        nxt = []
        for k in range(0, len(level), 2):
            e = level[k] + level[k + 1] if k + 1 < len(level) else level[k]
            r = Signal(e.shape(), name=f"{name}_l{depth}_{k // 2}")
            m.d[domain] += r.eq(e)
            nxt.append(r)
        level = nxt
        depth += 1
    return level[0], depth


def delay(m, value, n: int, *, domain: str = "sync", name: str = "dly"):
    """``value`` delayed by ``n`` registers (``n = 0``: ``value`` itself)."""
    v = value
    for k in range(n):
        r = Signal(Value.cast(v).shape(), name=f"{name}_{k}")
        m.d[domain] += r.eq(v)
        v = r
    return v
