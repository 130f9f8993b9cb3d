"""The simulation infrastructure (sim/) on a two-register stream pipeline."""

import numpy as np
import pytest

from tauflow.sim import runner
from tauflow.sim.loopback import LAYOUT, Loopback
from tauflow.sim.payload import Codec
from tauflow.sim.streams import STALLS


def test_codec_roundtrip():
    c = Codec(LAYOUT)
    beat = {"a": -3, "b": [1, 31, 0], "last": 1}
    assert c.unpack(c.pack(beat)) == beat
    with pytest.raises(ValueError):
        c.pack({"a": 256, "b": [0, 0, 0], "last": 0})


@pytest.mark.parametrize("stall_in", STALLS)
@pytest.mark.parametrize("stall_out", STALLS)
def test_loopback(stall_in, stall_out):
    rng = np.random.default_rng(5)
    n = 300
    data = {"a": rng.integers(-256, 256, n), "b": rng.integers(0, 32, (n, 3)),
            "stall_in": stall_in, "stall_out": stall_out, "seed": 3}
    runner.run(Loopback(), name="loopback", test_module="test_loopback", data=data)


def test_loopback_lint():
    runner.lint(Loopback(), name="loopback")


@pytest.mark.parametrize("stall", ["none", "random"])
def test_run_stream(stall):
    """The generic stream runner: columns in, columns and cycles out."""
    rng = np.random.default_rng(8)
    n = 200
    a, b = rng.integers(-256, 256, n), rng.integers(0, 32, (n, 3))
    res = runner.run_stream(Loopback(), name="loopback", layout_in=LAYOUT, layout_out=LAYOUT,
                            inputs={"a": a, "b": b, "last": np.arange(n) == n - 1},
                            stall_in=stall, stall_out=stall, scale=2)
    assert np.array_equal(res.out["a"], (a + 1 + 256) % 512 - 256)
    assert np.array_equal(res.out["b"], b)
    assert np.array_equal(res.out["last"], np.arange(n) == n - 1)
    if stall == "none":
        assert set(res.latency) == {2}
