"""One stall vocabulary for every bench: named patterns of go / stall cycles.

A :class:`Pattern` is a kind (:data:`KINDS`) and its parameters; for a seed it gives an
endless sequence of decisions, one per clock cycle: ``True`` lets a beat go (a source
may start a new beat, ``valid`` is never withdrawn before its transfer; a sink holds
``ready`` high), ``False`` stalls.  The random kinds draw from :class:`SplitMix64`, a
64-bit generator of a few integer operations that ``sim/stalls.h`` repeats in C++, so
the cocotb benches (:class:`~tauflow.sim.streams.Stall`, ``sim/test_core.py``), the
``amaranth.sim`` benches (``tests/rtl_bench.py``) and the Verilator-only testbench
(``sim/tb_core.cpp``) realise the same cycles for the same pattern and seed
(``tests/test_stalls.py`` compares them).

Kinds and parameters (defaults in brackets):

``none``
    every cycle goes.
``periodic(go [3], stall [2])``
    ``go`` cycles go, then ``stall`` cycles stall, repeated (the seed is unused).
``random(p [0.3], burst [1])``
    a fraction ``p`` of the cycles stall.  ``burst`` 1: each cycle on its own, stalling
    when a 32-bit draw is below ``floor(p * 2**32)``; more: alternating runs, a go run
    of 1 .. ``2 g - 1`` cycles (mean ``g = round(burst (1 - p) / p)``), then a stall run
    of 1 .. ``2 burst - 1`` (mean ``burst``).
``long(go_min [200], go_max [1000], stall_min [2000], stall_max [6000])``
    alternating runs, a go run of ``go_min .. go_max`` cycles, then a stall run of
    ``stall_min .. stall_max`` (uniform): long back-pressure.

A pattern is written as a spec string, ``kind`` or ``kind:name=value,...``
(``random:p=0.25``, ``periodic:go=2,stall=1``): :meth:`Pattern.parse`,
:attr:`Pattern.spec`, and the argument of ``tb_core``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

__all__ = ["STALLS", "KINDS", "Pattern", "SplitMix64", "pattern"]

#: The stall parameter of every data test: kinds each bench gives its own parameters.
STALLS = ("none", "periodic", "random")

#: Each kind's parameters and their defaults, in the order of :attr:`Pattern.params`.
KINDS: dict[str, dict[str, int | float]] = {
    "none": {},
    "periodic": {"go": 3, "stall": 2},
    "random": {"p": 0.3, "burst": 1},
    "long": {"go_min": 200, "go_max": 1000, "stall_min": 2000, "stall_max": 6000},
}

_MASK = (1 << 64) - 1


class SplitMix64:
    """The generator of the random kinds: SplitMix64 (Steele, Lea and Flood 2014), a
    64-bit counter stepped by the golden-ratio constant and mixed; seeded with any
    integer (taken modulo ``2**64``).  Mirrored by ``tauflow::SplitMix64`` in
    ``sim/stalls.h``."""

    def __init__(self, seed: int):
        self._state = int(seed) & _MASK

    def next64(self) -> int:
        self._state = z = (self._state + 0x9E3779B97F4A7C15) & _MASK
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
        return z ^ (z >> 31)

    def u32(self) -> int:
        """The high 32 bits of the next output."""
        return self.next64() >> 32

    def below(self, n: int) -> int:
        """Uniform in ``0 .. n - 1`` (``1 <= n < 2**32``; multiply and shift)."""
        return (self.u32() * n) >> 32


@dataclass(frozen=True)
class Pattern:
    """A named stall pattern: ``kind`` (a key of :data:`KINDS`) and ``params``, the
    kind's parameter values in :data:`KINDS` order.  Build with :func:`pattern` or
    :meth:`parse`."""

    kind: str
    params: tuple = ()

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown stall pattern {self.kind!r} (one of {list(KINDS)})")
        names = list(KINDS[self.kind])
        if len(self.params) != len(names):
            raise ValueError(f"{self.kind} takes {names}, got {self.params}")
        p = dict(zip(names, self.params))
        ints = [k for k in names if k != "p"]
        if any(int(p[k]) != p[k] or p[k] < 1 for k in ints):
            raise ValueError(f"{self.spec}: run lengths and burst are integers >= 1")
        if self.kind == "random" and not 0 < p["p"] < 1:
            raise ValueError(f"{self.spec}: p must lie in (0, 1)")
        if self.kind == "long" and (p["go_min"] > p["go_max"]
                                    or p["stall_min"] > p["stall_max"]):
            raise ValueError(f"{self.spec}: a minimum above its maximum")

    def __getattr__(self, name):
        names = KINDS.get(self.__dict__.get("kind"), {})
        if name in names:
            return self.params[list(names).index(name)]
        raise AttributeError(name)

    @property
    def spec(self) -> str:
        """The spec string (``random:p=0.3,burst=1``; ``none``), as :meth:`parse` reads
        it; floats are written to round-trip exactly (``repr``)."""
        if not self.params:
            return self.kind
        return self.kind + ":" + ",".join(f"{k}={v!r}" for k, v in
                                          zip(KINDS[self.kind], self.params))

    def __str__(self):
        return self.spec

    @classmethod
    def parse(cls, spec: str) -> "Pattern":
        """A pattern from its spec string; parameters left out take their defaults."""
        kind, _, rest = spec.strip().partition(":")
        values = {}
        for item in filter(None, rest.split(",")):
            k, _, v = item.partition("=")
            values[k.strip()] = float(v) if k.strip() == "p" else int(v)
        return pattern(kind, **values)

    def replace(self, **params) -> "Pattern":
        return pattern(self.kind, **{**dict(zip(KINDS[self.kind], self.params)), **params})

    @property
    def duty(self) -> float:
        """The expected fraction of cycles that go."""
        if self.kind == "none":
            return 1.0
        if self.kind == "periodic":
            return self.go / (self.go + self.stall)
        if self.kind == "long":
            g, s = self.go_min + self.go_max, self.stall_min + self.stall_max
            return g / (g + s)
        if self.burst == 1:
            return 1 - self._threshold() / 2**32
        g = self._go_mean()
        return g / (g + self.burst)

    def _threshold(self) -> int:
        return int(self.p * 2**32)

    def _go_mean(self) -> int:
        # round(burst * (1 - p) / p) in integers, as stalls.h computes it.
        t = self._threshold()
        return max(1, (2 * self.burst * (2**32 - t) + t) // (2 * t))

    def decisions(self, seed: int = 0) -> Iterator[bool]:
        """The endless decisions (``True``: go) for ``seed``."""
        if self.kind == "none":
            while True:
                yield True
        if self.kind == "periodic":
            go, stall = self.go, self.stall
            while True:
                yield from [True] * go
                yield from [False] * stall
        rng = SplitMix64(seed)
        if self.kind == "random" and self.burst == 1:
            t = self._threshold()
            while True:
                yield rng.u32() >= t
        if self.kind == "random":
            g, b = self._go_mean(), self.burst
            lo_go, n_go, lo_st, n_st = 1, 2 * g - 1, 1, 2 * b - 1
        else:
            lo_go, n_go = self.go_min, self.go_max - self.go_min + 1
            lo_st, n_st = self.stall_min, self.stall_max - self.stall_min + 1
        while True:
            yield from [True] * (lo_go + rng.below(n_go))
            yield from [False] * (lo_st + rng.below(n_st))

    def __iter__(self):
        return self.decisions(0)

    def take(self, n: int, seed: int = 0) -> list[bool]:
        """The first ``n`` decisions for ``seed``."""
        it = self.decisions(seed)
        return [next(it) for _ in range(n)]


def pattern(kind: str, **params) -> Pattern:
    """``pattern("periodic", go=2, stall=1)``: the pattern of ``kind`` with ``params``,
    the others at their :data:`KINDS` defaults."""
    if kind not in KINDS:
        raise ValueError(f"unknown stall pattern {kind!r} (one of {list(KINDS)})")
    unknown = set(params) - set(KINDS[kind])
    if unknown:
        raise ValueError(f"{kind} has no parameter {sorted(unknown)} "
                         f"(only {list(KINDS[kind])})")
    values = {**KINDS[kind], **params}
    return Pattern(kind, tuple(float(values[k]) if k == "p" else int(values[k])
                               for k in KINDS[kind]))

