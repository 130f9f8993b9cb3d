"""The spatial Gabor energy terms of one channel, described once for both spatial forms
(the parallel one, :mod:`.spatial_energy`, and the folded one, :mod:`.folded`).

A channel's temporal signals are ``re[0 .. F-1]`` and ``im[1 .. F-1]``
(``F = len(cfg.ft_pos)``; channel ``f`` and ``F + f - 1`` of the element,
:func:`signal_channel`).  Each **group** ``(f, s)`` (temporal frequency index ``f``,
spatial frequency ``s``, :func:`groups`) filters them by the spatial Gabor pair
``gabor_re[s]``, ``gabor_im[s]`` into up to four **products** (:data:`PARTS`):

* ``P_rr = gabor_re[s] * re[f]``, ``P_ri = gabor_im[s] * re[f]``,
* ``P_ir = gabor_re[s] * im[f]``, ``P_ii = gabor_im[s] * im[f]`` (``f >= 1`` only:
  ``fT = 0`` has no imaginary part),

and combines them into the complex outputs of :func:`group_values`, exactly
:func:`tauflow.model.fixed._energies`: ``+fT`` is ``(P_rr - P_ii, P_ri + P_ir)``,
``-fT`` is ``(P_rr + P_ii, P_ir - P_ri)``; ``fT = 0`` only ``(P_rr, P_ri)``.  Output
``+-fT`` of group ``(f, s)`` is the energy feature ``(c +- f) S + s``
(:func:`feature_index`, ``c = cfg.ft_count``, ``S = len(cfg.fs)``).  Each combined value
is rounded by ``shifts["spatial"]``, saturated to ``cfg.fx.spatial`` and squared; the
two squares of an output are summed.
"""

from __future__ import annotations

from tauflow.model.config import Config

__all__ = ["PARTS", "RR", "RI", "IR", "II", "groups", "part_filter", "part_signal",
           "signal_channel", "group_values", "combine", "feature_index"]

#: The products of a group, in this order (the index is the part's number).
PARTS = ("rr", "ri", "ir", "ii")
RR, RI, IR, II = range(4)


def groups(cfg: Config) -> list[tuple[int, int]]:
    """``(f, s)`` of each group in order: ``f = 0`` gives one output (``fT = 0``),
    ``f >= 1`` two (``+fT`` and ``-fT``)."""
    return [(f, s) for f in range(len(cfg.ft_pos)) for s in range(len(cfg.fs))]


def part_filter(part: int) -> str:
    """``"re"`` (the symmetric real taps: centre and pair sums) or ``"im"`` (the
    antisymmetric imaginary taps: pair differences) of the spatial Gabor of ``part``."""
    return "re" if part in (RR, IR) else "im"


def signal_channel(cfg: Config, f: int, imag: bool) -> int:
    """The element channel of the temporal signal ``re[f]`` or (``imag``) ``im[f]``."""
    if imag and f == 0:
        raise ValueError("fT = 0 has no imaginary temporal signal")
    return len(cfg.ft_pos) + f - 1 if imag else f


def part_signal(cfg: Config, f: int, part: int) -> int | None:
    """The element channel ``part`` of group ``f`` filters, or None (``P_ir``, ``P_ii``
    at ``f = 0``: zero)."""
    imag = part in (IR, II)
    return None if imag and f == 0 else signal_channel(cfg, f, imag)


def group_values(f: int) -> list[tuple[int, tuple, tuple]]:
    """The complex outputs of a group with temporal index ``f``: ``(sign, re, im)``,
    ``sign`` +1 for ``+fT`` (first) and -1 for ``-fT``, ``re`` and ``im`` each
    ``(part a, part b or None, sign of b)`` meaning ``a + sign * b``.  At ``f = 0``
    the ``+fT`` output of any ``f >= 1`` group with ``P_ir = P_ii = 0``."""
    if f == 0:
        return [(+1, (RR, None, 1), (RI, None, 1))]
    return [(+1, (RR, II, -1), (RI, IR, +1)),
            (-1, (RR, II, +1), (IR, RI, -1))]


def combine(term: tuple, ops):
    """``a + sign * b`` of :func:`group_values`'s ``term`` over ``ops`` (indexed by part;
    Amaranth values or integers)."""
    a, b, sign = term
    if b is None:
        return ops[a]
    return ops[a] + ops[b] if sign > 0 else ops[a] - ops[b]


def feature_index(cfg: Config, f: int, s: int, sign: int) -> int:
    """The energy feature of group ``(f, s)``'s ``sign`` (+1: ``+fT``) output."""
    return (cfg.ft_count + sign * f) * len(cfg.fs) + s
