"""The stall vocabulary (sim/stalls.py, sim/stalls.h): each kind's rule, and the C++
header giving the very decisions of the Python module for the same pattern and seed
(the Verilator-only testbench ``sim/tb_core.cpp`` uses the header)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tauflow.sim.stalls import KINDS, STALLS, Pattern, SplitMix64, pattern

SIM = Path(__file__).resolve().parents[1] / "sim"

#: Every kind at its defaults and with other parameters: the patterns the benches use.
PATTERNS = [pattern("none"), pattern("periodic"), pattern("periodic", go=2, stall=1),
            pattern("periodic", go=12, stall=8), pattern("random"),
            pattern("random", p=1 / 3), pattern("random", p=0.25),
            pattern("random", p=0.3, burst=4), pattern("random", p=0.05, burst=9),
            pattern("long"), pattern("long", go_min=3, go_max=5, stall_min=1, stall_max=2)]
SEEDS = [0, 1, 7, 12345, 2**64 - 1]
N = 20_000

DUMP = r"""
#include <cstdio>
#include <cstdlib>
#include "stalls.h"
int main(int argc, char **argv) {
    for (int k = 3; k < argc; ++k) {
        tauflow::Stall s(argv[k], std::strtoull(argv[1], nullptr, 10));
        long n = std::atol(argv[2]);
        for (long j = 0; j < n; ++j) std::putchar(s.next() ? '1' : '0');
        std::putchar('\n');
    }
    tauflow::SplitMix64 r(std::strtoull(argv[1], nullptr, 10));
    for (int j = 0; j < 8; ++j) std::printf("%llu\n", static_cast<unsigned long long>(r.next64()));
    return 0;
}
"""


@pytest.fixture(scope="module")
def dump(tmp_path_factory):
    cxx = shutil.which("g++") or shutil.which("c++")
    if cxx is None:
        pytest.skip("no C++ compiler")
    d = tmp_path_factory.mktemp("stalls")
    (d / "dump.cpp").write_text(DUMP)
    exe = d / "dump"
    subprocess.run([cxx, "-std=c++17", "-O1", "-Wall", "-Wextra", "-Werror", "-I", str(SIM),
                    str(d / "dump.cpp"), "-o", str(exe)], check=True)

    def run(seed, n, specs):
        out = subprocess.run([str(exe), str(seed), str(n), *specs], check=True,
                             capture_output=True, text=True).stdout.split("\n")
        return out[:len(specs)], [int(x) for x in out[len(specs):len(specs) + 8]]
    return run


@pytest.mark.parametrize("seed", SEEDS)
def test_cpp_equals_python(dump, seed):
    lines, words = dump(seed, N, [p.spec for p in PATTERNS])
    rng = SplitMix64(seed)
    assert words == [rng.next64() for _ in range(8)]
    for p, line in zip(PATTERNS, lines):
        want = "".join("1" if g else "0" for g in p.take(N, seed))
        assert line == want, f"{p.spec} seed {seed}: first difference at cycle " \
            f"{next(k for k, (a, b) in enumerate(zip(line, want)) if a != b)}"


def test_splitmix64_reference():
    # The published first outputs of SplitMix64 seeded with 1234567 (Vigna's splitmix64.c).
    r = SplitMix64(1234567)
    assert [r.next64() for _ in range(3)] == [6457827717110365317, 3203168211198807973,
                                              9817491932198370423]


def test_names():
    assert STALLS == ("none", "periodic", "random")
    assert set(STALLS) <= set(KINDS)
    for p in PATTERNS:
        assert Pattern.parse(p.spec) == p
    assert Pattern.parse("random:p=0.25") == pattern("random", p=0.25, burst=1)
    assert pattern("periodic", go=2).spec == "periodic:go=2,stall=2"
    assert pattern("random").replace(burst=3) == pattern("random", p=0.3, burst=3)
    assert pattern("long").stall_max == 6000
    for bad in (lambda: pattern("sometimes"), lambda: pattern("random", q=1),
                lambda: pattern("random", p=1.5), lambda: pattern("periodic", go=0),
                lambda: pattern("long", go_min=9, go_max=3)):
        with pytest.raises(ValueError):
            bad()


def runs(d: np.ndarray):
    """Lengths of the go runs and the stall runs of a decision sequence (whole ones)."""
    edges = np.flatnonzero(np.diff(d.astype(np.int8))) + 1
    parts = np.split(d, edges)[1:-1]
    return ([len(r) for r in parts if r[0]], [len(r) for r in parts if not r[0]])


def test_none():
    assert all(pattern("none").take(1000, 3))


@pytest.mark.parametrize("go,stall", [(3, 2), (2, 1), (1, 5), (12, 8)])
def test_periodic(go, stall):
    p = pattern("periodic", go=go, stall=stall)
    d = p.take(10 * (go + stall), seed=9)
    assert d == ([True] * go + [False] * stall) * 10
    assert p.take(50, seed=1) == p.take(50, seed=2)        # the seed is unused
    assert p.duty == go / (go + stall)


@pytest.mark.parametrize("prob", [0.05, 0.25, 0.3, 1 / 3, 0.9])
def test_random(prob):
    p = pattern("random", p=prob)
    d = np.array(p.take(200_000, seed=4))
    assert abs((~d).mean() - prob) < 0.005
    assert abs(d.mean() - p.duty) < 0.005
    # Independent cycles: a stall as likely after a stall as after a go.
    assert abs((~d[1:][~d[:-1]]).mean() - prob) < 0.01
    assert p.take(100, seed=1) != p.take(100, seed=2)
    assert p.take(100, seed=5) == p.take(100, seed=5)


@pytest.mark.parametrize("prob,burst", [(0.3, 4), (0.3, 10), (0.05, 9), (0.5, 2)])
def test_random_bursts(prob, burst):
    p = pattern("random", p=prob, burst=burst)
    d = np.array(p.take(400_000, seed=8))
    go, st = runs(d)
    g = round(burst * (1 - prob) / prob)
    assert min(st) == 1 and max(st) == 2 * burst - 1
    assert abs(np.mean(st) - burst) < 0.05 * burst
    assert min(go) == 1 and max(go) == 2 * g - 1
    assert abs(np.mean(go) - g) < 0.05 * g
    assert abs((~d).mean() - prob) < 0.02
    assert abs(d.mean() - p.duty) < 0.01


def test_long():
    p = pattern("long")
    d = np.array(p.take(2_000_000, seed=12))
    go, st = runs(d)
    assert 200 <= min(go) and max(go) <= 1000 and 2000 <= min(st) and max(st) <= 6000
    assert abs(np.mean(go) - 600) < 40 and abs(np.mean(st) - 4000) < 250
    assert d[:200].all()                          # a go run first
    assert abs(d.mean() - p.duty) < 0.03
