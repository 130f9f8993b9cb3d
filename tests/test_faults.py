"""The memory fault rules (sim/faults.py) without a simulator: spec strings, each
selector, the first rule deciding, the seeded draw, and ``FaultyMemory`` on a stand-in
for cocotbext-axi's ``AxiRam`` (its access hooks and R / B channel ``send``, run as
cocotbext-axi's slave runs them: the beat's response OKAY, SLVERR when the access
raises, then sent)."""

from __future__ import annotations

import asyncio
from types import SimpleNamespace

import pytest

from tauflow.rtl.axi4 import DECERR, OKAY, SLVERR
from tauflow.sim.faults import Fault, FaultyMemory, _Rules


def hits(rules, beats):
    """Indices of the beats (``(addr, length)`` each) the rules hit."""
    d = _Rules(list(enumerate(rules)))
    return [k for k, (a, n) in enumerate(beats) if d.select(a, n) is not None]


BEATS = [(8 * k, 8) for k in range(100)]


@pytest.mark.parametrize("spec", ["read", "write:resp=decerr",
                                  "read:first=120,count=1",
                                  "write:lo=4096,hi=8192,p=0.01,seed=3,limit=2"])
def test_spec_round_trip(spec):
    f = Fault.parse(spec)
    assert f.spec == spec and Fault.parse(f.spec) == f
    assert Fault.parse("write:lo=0x1000,hi=0x2000") == Fault("write", lo=4096, hi=8192)


@pytest.mark.parametrize("spec,match", [
    ("fetch", "direction"), ("read:resp=exokay", "response"), ("read:first=-1", "integers"),
    ("read:lo=16,hi=8", "empty"), ("read:p=0", "p must"), ("read:beat=3", "unknown parameter")])
def test_bad_specs(spec, match):
    with pytest.raises(ValueError, match=match):
        Fault.parse(spec)


def test_selectors():
    assert hits([Fault("read", first=5, count=2)], BEATS) == [5, 6]
    assert hits([Fault("read", first=97)], BEATS) == [97, 98, 99]
    # Overlapping the byte range 20 .. 39: beats 2 (16..23) to 4 (32..39).
    assert hits([Fault("read", lo=20, hi=40)], BEATS) == [2, 3, 4]
    assert hits([Fault("read", lo=20, hi=40, limit=1)], BEATS) == [2]
    assert hits([Fault("read", first=3, lo=20, hi=40)], BEATS) == [3, 4]
    assert hits([Fault("read", first=50, count=1), Fault("read", first=10, count=1)],
                BEATS) == [10, 50]


def test_seeded_draw():
    rule = [Fault("write", p=0.3, seed=9)]
    a, b = hits(rule, BEATS), hits(rule, BEATS)
    assert a == b and 0 < len(a) < len(BEATS)
    assert hits([Fault("write", p=0.3, seed=10)], BEATS) != a


class StandIn:
    """The parts of an ``AxiRam`` that :class:`FaultyMemory` replaces, and its slave's
    handling of one beat."""

    def __init__(self):
        self.mem = bytearray(64)
        self.sent = {"r": [], "b": []}

        async def read(addr, length):
            return bytes(self.mem[addr:addr + length])

        async def write(addr, data):
            self.mem[addr:addr + len(data)] = data

        def channel(name):
            async def send(obj):
                self.sent[name].append(obj)
            return SimpleNamespace(send=send)

        self.read_if = SimpleNamespace(_read=read, r_channel=channel("r"))
        self.write_if = SimpleNamespace(_write=write, b_channel=channel("b"))

    async def read_beat(self, addr):
        r = SimpleNamespace(rresp=OKAY, rdata=None)
        try:
            r.rdata = await self.read_if._read(addr, 8)
        except Exception:
            r.rdata, r.rresp = bytes(8), SLVERR
        await self.read_if.r_channel.send(r)

    async def write_burst(self, addr, beats):
        b = SimpleNamespace(bresp=OKAY)
        for k in range(beats):
            try:
                await self.write_if._write(addr + 8 * k, bytes([0xAA]) * 8)
            except Exception:
                b.bresp = SLVERR
        await self.write_if.b_channel.send(b)


def test_faulty_memory():
    ram = StandIn()
    fm = FaultyMemory(ram, ["read:first=1,count=1,resp=decerr", "write:first=1,count=1",
                            Fault("write", first=2, count=1, resp="decerr")])

    async def traffic():
        for a in (0, 8, 16):
            await ram.read_beat(a)
        await ram.write_burst(0, 2)          # beat 1 SLVERR
        await ram.write_burst(16, 2)         # beat 2 DECERR
        await ram.write_burst(32, 2)
    asyncio.run(traffic())
    assert [r.rresp for r in ram.sent["r"]] == [OKAY, DECERR, OKAY]
    assert [b.bresp for b in ram.sent["b"]] == [SLVERR, DECERR, OKAY]
    # The writes hit are dropped.
    assert ram.mem[:8] == b"\xaa" * 8 and ram.mem[8:24] == bytes(16)
    assert ram.mem[24:48] == b"\xaa" * 24
    assert [(h["op"], h["beat"], h["addr"], h["resp"], h["rule"]) for h in fm.hits] == [
        ("read", 1, 8, DECERR, 0), ("write", 1, 8, SLVERR, 1), ("write", 2, 16, DECERR, 2)]
