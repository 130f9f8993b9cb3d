"""Error responses from the benches' AXI4 memory: chosen read and write beats answer
SLVERR or DECERR instead of OKAY.

A :class:`Fault` is one rule for one direction (``op``, ``"read"`` or ``"write"``) and
the response code it answers (``resp``, ``"slverr"`` or ``"decerr"``).  Beats of each
direction are numbered from 0 in the order the memory serves them (read beats as it
sends them, write beats as it stores them: one per beat whose byte strobes are
contiguous, as the frame store's, all set, are).  A beat is hit when all of the rule's
selectors hold:

``first``, ``count`` [0, all]
    its index lies in ``first .. first + count - 1`` (``count`` 0: every beat from
    ``first`` on);
``lo``, ``hi`` [0, no limit]
    its bytes overlap the byte range ``lo .. hi - 1``;
``p``, ``seed`` [1, 0]
    a draw of the rule's own :class:`~tauflow.sim.stalls.SplitMix64` (seeded with
    ``seed``, one draw per beat the other selectors let through) falls below
    ``floor(p * 2**32)``; ``p`` 1 draws nothing;
``limit`` [0: none]
    the rule has hit fewer than ``limit`` beats so far.

The first rule that hits a beat decides.  A read beat hit returns zero data with
``rresp`` the rule's code; a write beat hit is dropped (the memory keeps its old bytes)
and its burst's ``bresp`` is the largest code of its beats hit (DECERR above SLVERR).
So for a given design, stimulus and stall seed the same beats fail in every run.

A rule is written as a spec string, ``op`` or ``op:name=value,...`` (integers in any
base Python reads: ``write:lo=0x1000,hi=0x2000,p=0.01,seed=3``,
``read:first=120,count=1,resp=decerr``): :meth:`Fault.parse`, :attr:`Fault.spec`.

:class:`FaultyMemory` applies rules to a cocotbext-axi ``AxiRam`` (``sim/test_core.py``,
``sim/test_ddr_history.py``).  cocotbext-axi has no fault injection of its own: its
slave answers SLVERR when the per-beat access (``_read`` / ``_write`` of its read and
write interfaces) raises, and never DECERR.  So the access hooks raise for the beats
hit, and the response code of the beat (read) or burst (write) is set to the rule's on
its way out (the ``send`` of the R and B channels).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from tauflow.rtl.axi4 import DECERR, OKAY, SLVERR

from .stalls import SplitMix64

__all__ = ["Fault", "FaultyMemory", "OPS", "RESPS"]

#: The directions a rule applies to.
OPS = ("read", "write")
#: The error responses by name.
RESPS = {"slverr": SLVERR, "decerr": DECERR}


@dataclass(frozen=True)
class Fault:
    """One rule: which beats of direction ``op`` answer ``resp`` (module docstring)."""

    op: str
    resp: str = "slverr"
    first: int = 0
    count: int = 0
    lo: int = 0
    hi: int = 0
    p: float = 1.0
    seed: int = 0
    limit: int = 0

    def __post_init__(self):
        if self.op not in OPS:
            raise ValueError(f"unknown fault direction {self.op!r} (one of {list(OPS)})")
        if self.resp not in RESPS:
            raise ValueError(f"unknown response {self.resp!r} (one of {list(RESPS)})")
        ints = {f.name: getattr(self, f.name) for f in fields(self)
                if f.name not in ("op", "resp", "p")}
        bad = [k for k, v in ints.items() if not isinstance(v, int) or v < 0]
        if bad:
            raise ValueError(f"{self.spec}: {', '.join(bad)} must be integers >= 0")
        if self.hi and self.hi <= self.lo:
            raise ValueError(f"{self.spec}: an empty address range")
        if not 0 < self.p <= 1:
            raise ValueError(f"{self.spec}: p must lie in (0, 1]")

    @property
    def code(self) -> int:
        """The AXI response code (``rresp`` / ``bresp``)."""
        return RESPS[self.resp]

    @property
    def spec(self) -> str:
        """The spec string, the parameters that differ from their defaults only."""
        default = Fault(self.op)
        items = [f"{f.name}={v!r}" if f.name == "p" else f"{f.name}={v}"
                 for f in fields(self)[1:]
                 if (v := getattr(self, f.name)) != getattr(default, f.name)]
        return self.op + (":" + ",".join(items) if items else "")

    def __str__(self):
        return self.spec

    @classmethod
    def parse(cls, spec: str) -> "Fault":
        op, _, rest = spec.strip().partition(":")
        names = {f.name for f in fields(cls)} - {"op"}
        values = {}
        for item in filter(None, rest.split(",")):
            k, _, v = (s.strip() for s in item.partition("="))
            if k not in names:
                raise ValueError(f"{spec!r}: unknown parameter {k!r} (one of {sorted(names)})")
            values[k] = v if k == "resp" else float(v) if k == "p" else int(v, 0)
        return cls(op, **values)


class _Injected(Exception):
    """Raised by an access hook for a beat hit (cocotbext-axi then answers SLVERR)."""


class _Rules:
    """The beat counters and rule states of one direction."""

    def __init__(self, rules: list[tuple[int, Fault]]):
        self.rules = rules
        self.rngs = [SplitMix64(r.seed) for _, r in rules]
        self.hits = [0] * len(rules)
        self.beat = 0

    def select(self, addr: int, length: int) -> tuple[int, Fault] | None:
        """The rule (its index, itself) that hits the next beat (``length`` bytes at
        ``addr``), if any."""
        k, self.beat = self.beat, self.beat + 1
        for j, (index, r) in enumerate(self.rules):
            if k < r.first or (r.count and k >= r.first + r.count):
                continue
            if addr + length <= r.lo or (r.hi and addr >= r.hi):
                continue
            if r.p < 1 and self.rngs[j].u32() >= int(r.p * 2**32):
                continue
            if r.limit and self.hits[j] >= r.limit:
                continue
            self.hits[j] += 1
            return index, r
        return None


class FaultyMemory:
    """The rules ``faults`` (:class:`Fault` or spec strings) applied to the cocotbext-axi
    ``AxiRam`` ``ram`` from now on (its beats numbered from here).

    ``hits`` lists every beat hit, in order, as a dict: ``op``, ``beat`` (its index),
    ``addr``, ``length`` (its bytes), ``resp`` (the code), ``rule`` (the rule's index in
    ``faults``) and ``cycle`` (``cycle()`` when the memory served it, if given)."""

    def __init__(self, ram, faults, *, cycle=None):
        rules = [f if isinstance(f, Fault) else Fault.parse(f) for f in faults]
        self.faults = rules
        self.hits: list[dict] = []
        self._cycle = cycle
        self._dir = {op: _Rules([(k, r) for k, r in enumerate(rules) if r.op == op])
                     for op in OPS}
        self._resp = {op: OKAY for op in OPS}
        rd, wr = ram.read_if, ram.write_if
        read, write = rd._read, wr._write
        send_r, send_b = rd.r_channel.send, wr.b_channel.send

        async def faulty_read(addr, length):
            self._check("read", addr, length)
            return await read(addr, length)

        async def faulty_write(addr, data):
            self._check("write", addr, len(data))
            await write(addr, data)

        async def r_out(r):
            if self._resp["read"] != OKAY:
                r.rresp, self._resp["read"] = self._resp["read"], OKAY
            await send_r(r)

        async def b_out(b):
            if self._resp["write"] != OKAY:
                b.bresp, self._resp["write"] = self._resp["write"], OKAY
            await send_b(b)

        rd._read, wr._write = faulty_read, faulty_write
        rd.r_channel.send, wr.b_channel.send = r_out, b_out

    def _check(self, op: str, addr: int, length: int):
        d = self._dir[op]
        beat = d.beat
        hit = d.select(addr, length)
        if hit is None:
            return
        index, rule = hit
        self._resp[op] = max(self._resp[op], rule.code)
        self.hits.append({"op": op, "beat": beat, "addr": addr, "length": length,
                          "resp": rule.code, "rule": index,
                          "cycle": self._cycle() if self._cycle else None})
        raise _Injected(f"injected {rule.resp} on {op} beat {beat} at {addr:#x}")
