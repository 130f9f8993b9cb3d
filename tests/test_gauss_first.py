# amaranth: UnusedElaboratable=no
# (Amaranth reads that option on line 1 only: constructor-error tests leave components unelaborated.)
"""The Gauss-first order of the fixed-point model (``Formats.gauss_first``): each
channel's spatial Gauss on the DoG frame, then that channel's temporal filter."""

import subprocess
import sys

import numpy as np
import pytest

from tauflow.model import fixed
from tauflow.model.config import DEFAULT, Fmt, small_config
from tauflow.model.forest import load_default
from tauflow.model.nodemem import QuantForest
from tauflow.model.pipeline import FloatModel
from tauflow.model.widths import float_difference, validation_sequences

from test_model_stream import _looming, _same, random_forest


def gauss_first(cfg, **formats):
    return cfg.replace(fx=cfg.fx.replace(gauss_first=True, **formats))


@pytest.mark.parametrize("stride", [1, 2])
def test_stream_equals_direct_form(stride):
    """Both streams (compiled and NumPy, one and two threads) give the direct form's
    bits, and their kept energies are ``FixedModel.energies``'."""
    cfg = gauss_first(small_config(stride=stride))
    forest = random_forest(cfg)
    frames = _looming(cfg, cfg.nt + 2, h=37, w=53)
    model = fixed.FixedModel(cfg, forest)
    ref = list(model.run_reference(frames))
    assert len(ref) == 3 and ref[0].valid.any()
    dogs = np.stack([model.dog(f) for f in frames[-cfg.nt:]])
    want = model.energies(dogs)
    for fast in (True, False):
        for jobs in (1, 2):
            s = model.stream(jobs, keep_energies=True, fast=fast)
            got = [r for r in (s.push(f) for f in frames) if r is not None]
            assert len(got) == 3
            for a, b in zip(got, ref):
                _same(a, b, True)
            for g, w in zip(s.energies(), want):
                assert np.array_equal(g, w)


def test_only_the_roundings_move():
    """With words wide enough that no rounding discards a bit, each channel's Gauss then
    temporal filter gives exactly the temporal filter then the Gauss: the same filters
    on the same axes, only in another order.  With the shipped words the two orders
    differ at some pixels."""
    base = small_config()
    tp = fixed.taps(base)
    tf = 17 + 4                        # temporal_coef.frac + dog.frac: temporal shift 0
    exact = dict(temporal=Fmt(48, tf), spatial_mid=Fmt(48, tf + 17))
    tfirst = base.replace(fx=base.fx.replace(**exact))
    gfirst = gauss_first(base, gauss_dog=Fmt(48, 17 + 4), **exact)
    assert fixed.shifts(tfirst)["temporal"] == fixed.shifts(tfirst)["spatial_mid"] == 0
    assert fixed.shifts(gfirst)["gauss_dog"] == fixed.shifts(gfirst)["temporal"] == 0
    d = np.random.default_rng(3).integers(-64, 64, (base.nt, 13, 17))
    re, im = fixed.temporal(d, tfirst)
    for axis, filt in (("y", fixed._rows_filter), ("x", fixed._cols_filter)):
        gre, gim = fixed.temporal(fixed.gauss_dog(d, gfirst, axis), gfirst)
        assert np.array_equal(gre, filt(tp.gauss, re))
        assert np.array_equal(gim, filt(tp.gauss, im))
        assert np.abs(gre).max() > 2**30                    # not a zero test
    forest = random_forest(base)
    frames = _looming(base, base.nt)
    a = next(fixed.FixedModel(base, forest).run(frames)).codes["vx"]
    b = next(fixed.FixedModel(gauss_first(base), forest).run(frames)).codes["vx"]
    assert 0 < (a != b).mean() < 0.2       # a rounding can flip a tree's branch


@pytest.fixture(scope="module")
def validation():
    forest = load_default(DEFAULT)
    cfg = forest.config
    seqs = validation_sequences(cfg, 2)
    ref = [list(FloatModel(cfg, forest).run(f))[-1] for f in seqs]
    return cfg, forest, seqs, ref


def test_gauss_first_follows_the_float_model(validation):
    """On validation sequences the shipped Gauss-first words keep the fixed flow as
    close to the float flow as the temporal-first order does (within 10%), and a word
    four fractional bits short of them does not."""
    cfg, forest, seqs, ref = validation
    tf = float_difference(fixed.FixedModel(cfg, forest), ref, seqs)
    gf = float_difference(fixed.FixedModel(gauss_first(cfg), forest), ref, seqs)
    short = float_difference(fixed.FixedModel(gauss_first(cfg, gauss_dog=Fmt(8, 0)), forest),
                             ref, seqs)
    assert 0 < tf["mean_abs_diff"] < 0.03
    assert gf["mean_abs_diff"] < 1.1 * tf["mean_abs_diff"]
    assert short["mean_abs_diff"] > 1.1 * tf["mean_abs_diff"]


def test_the_rtl_gauss_first_order_needs_the_grid():
    """The RTL's Gauss-first stage is the stride-2 grid's (rtl/gauss_first.py): at
    stride 1 the pipeline refuses the order; the temporal-first stage function refuses
    it too."""
    from tauflow.rtl.pipeline import Pipeline
    cfg = gauss_first(small_config())
    q = QuantForest.from_forest(random_forest(cfg), cfg)
    with pytest.raises(ValueError, match="needs Formats.gauss_first and stride 2"):
        Pipeline(cfg=cfg, qforest=q, width=40, height=32)
    with pytest.raises(ValueError, match="gauss_first_energy"):
        fixed.spatial_energy(np.zeros((2, 9, 9)), np.zeros((2, 9, 9)), cfg)


def test_ops_on_the_grid():
    """Gauss first at stride 2, per camera pixel: the DoG at every pixel, each channel's
    Gauss (21 products after the pre-add) and its temporal filter (128) on every second
    line, the Gabor pass and energies at a quarter of the pixels."""
    t1 = fixed.op_counts(DEFAULT)
    g2 = fixed.op_counts(gauss_first(DEFAULT.replace(stride=2)))
    gabor = t1["used"]["spatial Gabor (4 real products, pre-add)"][0]
    energy = t1["used"]["energy"][0]
    assert g2["gauss_first"] and g2["grid_total"][0] == 84 + 21 + 128 + (gabor + energy) / 4
    assert 3.9 < t1["used_total"][0] / g2["grid_total"][0] < 4.1
    p = subprocess.run([sys.executable, "-m", "tauflow.model.cli", "fixed", "ops",
                        "--stride", "2", "--gauss-first"], capture_output=True, text=True,
                       check=True)
    assert f"temporal-first order at stride 1 ({t1['used_total'][0]})" in p.stdout
    p = subprocess.run([sys.executable, "-m", "tauflow.model.cli", "fixed", "sweep",
                        "--validation", "0"], capture_output=True, text=True)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines()[-1].endswith("a whole number of at least 1, got '0'")
