"""The probe grid (``Config.stride``): flow, divergence, smoothing and TTC at every s-th
pixel of every s-th row, in the float and the fixed-point model (the RTL's:
``tests/test_rtl_pipeline.py::test_pipeline_probe_grid``)."""

import subprocess
import sys

import numpy as np
import pytest

from tauflow.model import data, fixed, sequences, ttc
from tauflow.model.config import DEFAULT
from tauflow.model.pipeline import FloatModel

from helpers import small_forest


@pytest.mark.parametrize("bad", [0, 3, 6, -2])
def test_stride_must_be_a_power_of_two(bad):
    with pytest.raises(ValueError, match="power of two"):
        DEFAULT.replace(stride=bad)


def test_smoothing_window_keeps_its_size_in_camera_pixels():
    assert DEFAULT.smooth == 41
    assert DEFAULT.replace(stride=2).smooth == 21
    assert DEFAULT.replace(stride=4).smooth == 11
    assert DEFAULT.replace(stride=2, smooth_size=15).smooth == 15
    assert DEFAULT.replace(stride=2).max_invalid == int(0.25 * 21 * 21)


def test_grid_divergence_of_a_known_expansion():
    """A flow field ``a (x - cx), a (y - cy)`` has divergence 2a; sampled every 2nd and 4th
    pixel, the grid divergence (differences over 2s pixels, divided by 2s) is 2a too."""
    a = 0.0125
    y, x = np.mgrid[0:48, 0:64].astype(float)
    ok = np.ones(x.shape, bool)
    for s in (1, 2, 4):
        cfg = DEFAULT.replace(stride=s)
        g = cfg.grid
        div, valid = ttc.divergence(g(a * (x - 31.5)), g(a * (y - 23.5)), g(ok), g(ok), s)
        assert div.shape == (48 // s, 64 // s)
        assert np.allclose(div[valid], 2 * a) and valid[1:-1, 1:-1].all()


@pytest.fixture(scope="module")
def looming():
    cfg, forest = small_forest()
    img = data.validation_images(1)[0][1][40:136, 60:188]
    return cfg, forest, sequences.looming(img, 0.03, cfg.nt).frames


def test_float_model_on_the_grid(looming):
    cfg, forest, frames = looming
    full = list(FloatModel(cfg, forest).run(frames))[-1]
    cfg2 = cfg.replace(stride=2)
    grid = list(FloatModel(cfg2, forest).run(frames))[-1]
    # The flow at a grid pixel does not depend on the stride.
    assert grid.vx.shape == (48, 64)
    assert np.array_equal(grid.vx, full.vx[::2, ::2])
    assert np.array_equal(grid.valid_y, full.valid_y[::2, ::2])
    # Divergence and smoothing on the grid, by the stage functions.
    div, ok = ttc.divergence(grid.vx, grid.vy, grid.valid_x, grid.valid_y, 2)
    ds, valid = ttc.smooth(div, ok, cfg2)
    assert cfg2.smooth == 5
    assert np.array_equal(grid.div_s, ds) and np.array_equal(grid.div_valid, valid)
    assert valid.any()
    # A looming scene expands: the grid and the full map agree on the sign and roughly on
    # the mean divergence (the same flow, differenced over 4 instead of 2 pixels).
    m1, m2 = full.div_s[full.div_valid].mean(), grid.div_s[grid.div_valid].mean()
    assert m1 > 0 and m2 > 0 and abs(m2 - m1) < 0.35 * m1


def test_fixed_model_on_the_grid_follows_the_float_one(looming):
    cfg, forest, frames = looming
    cfg2 = cfg.replace(stride=2)
    full = list(fixed.FixedModel(cfg, forest).run(frames))[-1]
    flow = (full.frame, full.vx, full.vy, full.valid_x, full.valid_y)
    fx = fixed.FixedModel(cfg2, forest).from_flow(*flow)
    streamed = list(fixed.FixedModel(cfg2, forest).run(frames))[-1]
    assert all(np.array_equal(streamed.codes[k], v) for k, v in fx.codes.items())
    fl = FloatModel(cfg2, forest).from_flow(*flow)
    c = fx.codes
    assert c["vx"].shape == (48, 64)
    # div2 is 2 s div in flow codes; div_s rounds the window mean to the div format.
    assert np.allclose(c["div2"] * cfg.fx.flow.lsb / 4, fl.div)
    assert np.array_equal(fx.div_valid, fl.div_valid)
    assert np.abs(fx.div_s - fl.div_s)[fl.div_valid].max() <= cfg.fx.div.lsb
    # The TTC of the stride-2 divergence (not of twice it): the table's value nearest
    # the float model's, where that is inside the table.
    t_fl, t_fx = ttc.heat_value(fl.ttc, cfg2), fx.ttc
    inside = fl.div_valid & (t_fl > cfg.ttc_min) & (t_fl < cfg.ttc_max - cfg.ttc_step)
    assert inside.sum() > 100
    assert np.abs(t_fx - t_fl)[inside].max() <= cfg.ttc_step / 2 + 0.02
    assert fixed.shifts(cfg2)["div"] == fixed.shifts(cfg)["div"] + 1


def test_ops_per_camera_pixel_fall_on_the_grid():
    one = fixed.op_counts(DEFAULT)
    two = fixed.op_counts(DEFAULT.replace(stride=2))
    assert one["grid_total"] == one["used_total"]
    keys = list(one["used"])
    g, u = two["grid"], two["used"]
    assert g[keys[0]] == u[keys[0]] and g[keys[1]] == u[keys[1]]      # DoG, temporal
    assert g[keys[2]][0] == u[keys[2]][0] / 2                           # first spatial pass
    assert g[keys[3]][0] == u[keys[3]][0] / 4                           # Gabor pass
    assert 3 < one["used_total"][0] / two["grid_total"][0] < 4


def test_cli_rejects_a_bad_stride_in_one_line():
    p = subprocess.run([sys.executable, "-m", "tauflow.model.cli", "fixed", "ops",
                        "--stride", "3"], capture_output=True, text=True)
    assert p.returncode == 2
    assert "--stride: a power of two" in p.stderr.strip().splitlines()[-1]
    p = subprocess.run([sys.executable, "-m", "tauflow.model.cli", "fixed", "ops",
                        "--stride", "2"], capture_output=True, text=True, check=True)
    assert "probe grid, stride 2" in p.stdout
