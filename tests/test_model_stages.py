"""Float model, stage by stage, against closed-form cases and direct formulas."""

import math

import numpy as np
import pytest

from tauflow.model import energy, ttc
from tauflow.model.config import DEFAULT, Config, gabor_taps, small_config
from tauflow.model.pipeline import vote, voting_weights


def test_paper_parameters():
    cfg = DEFAULT
    assert len(cfg.ft) == 17 and cfg.ft[0] == pytest.approx(-0.4) and cfg.ft[-1] == pytest.approx(0.4)
    assert cfg.n_features == 68
    assert len(cfg.ft_pos) == 9
    assert cfg.ttc_table.size == 46
    assert cfg.ttc_table[0] == pytest.approx(0.5) and cfg.ttc_table[-1] == pytest.approx(5.0)
    assert cfg.vote_speeds.size == 161
    assert cfg.margin == 40


@pytest.mark.parametrize("bad", [dict(ns=40), dict(nt=2), dict(feature="log"),
                                 dict(dog_band=(0.3, 0.2)), dict(fs=(0.6,))])
def test_config_rejects_bad_values(bad):
    with pytest.raises(ValueError):
        DEFAULT.replace(**bad)


def test_small_config_constructible():
    cfg = small_config()
    assert cfg.ns == 9 and cfg.nt == 5 and cfg.n_features == 3 * 2


def test_dog_passband_edges():
    """Each Gaussian's response is one half at its band edge; DC is rejected."""
    cfg = DEFAULT
    g1, g2 = cfg.dog_taps
    k = np.arange(cfg.dog_size) - cfg.dog_size // 2
    resp = lambda g, f: abs(np.sum(g * np.exp(-2j * np.pi * f * k)))
    assert resp(g1, cfg.dog_band[1]) == pytest.approx(0.5, abs=0.005)  # sampled sigma 0.75
    assert resp(g2, cfg.dog_band[0]) == pytest.approx(0.5, abs=0.02)  # 41 taps truncate
    flat = np.full((2, 60, 60), 0.7)
    assert np.abs(energy.dog(flat, cfg)[:, 25:35, 25:35]).max() < 1e-12


def test_conv_matrix_is_zero_padded_convolution():
    rng = np.random.default_rng(1)
    x = rng.normal(size=50)
    h = rng.normal(size=7) + 1j * rng.normal(size=7)
    ref = np.convolve(x, h, mode="same")
    assert np.allclose(energy.conv_matrix(h, 50) @ x, ref)
    rows = np.array([0, 13, 49])
    assert np.allclose(energy.conv_matrix(h, 50, rows) @ x, ref[rows])


def _direct_energy(it_full, cfg, channel):
    """Reference: every (fS, fT) filter applied directly, negative fT by its own kernel."""
    out = []
    for ft in cfg.ft:
        k = gabor_taps(cfg.nt, ft)
        # it_full: (nt, H, W) window; temporal output at the centre frame.
        itf = np.tensordot(k[::-1], it_full, axes=(0, 0))
        for fs in cfg.fs:
            g = gabor_taps(cfg.ns, fs)
            gs = cfg.gauss_s_taps
            if channel == "x":
                a = np.apply_along_axis(lambda c: np.convolve(c, gs, "same"), 0, itf)
                b = np.apply_along_axis(lambda r: np.convolve(r, g, "same"), 1, a)
            else:
                a = np.apply_along_axis(lambda r: np.convolve(r, gs, "same"), 1, itf)
                b = np.apply_along_axis(lambda c: np.convolve(c, g, "same"), 0, a)
            out.append(np.abs(b) ** 2)
    return np.stack(out)


def test_energy_symmetry_savings_match_direct_filters():
    """Non-negative fT only, conj for -fT and -fS: same energies as all 68 filters."""
    cfg = small_config(fs=(0.12, 0.25), ft_count=2, ft_step=0.15)
    rng = np.random.default_rng(2)
    dogs = rng.normal(size=(cfg.nt, 20, 24))
    ex, ey = energy.spatial_energy(energy.temporal(dogs, cfg), cfg)
    assert np.allclose(ex, _direct_energy(dogs, cfg, "x"))
    assert np.allclose(ey, _direct_energy(dogs, cfg, "y"))


def test_sampled_energy_equals_full_frame():
    cfg = small_config()
    rng = np.random.default_rng(3)
    it = energy.temporal(rng.normal(size=(cfg.nt, 30, 40)), cfg)
    rows, cols = np.array([0, 7, 29]), np.array([3, 20, 39])
    fx, fy = energy.spatial_energy(it, cfg)
    sx, sy = energy.spatial_energy(it, cfg, rows, cols)
    assert np.allclose(sx, fx[:, rows][:, :, cols]) and np.allclose(sy, fy[:, rows][:, :, cols])


@pytest.mark.parametrize("v", [-2.0, 1.0, 2.0])
def test_gabor_bank_peaks_at_tuned_speed(v):
    """A grating at fS drifting at v px/frame excites fT = -fS v most (horizontal channel)."""
    cfg = DEFAULT
    fs = 0.1
    h, w = 81, 81
    x = np.arange(w)
    frames = np.stack([np.broadcast_to(np.cos(2 * np.pi * fs * (x - v * t)), (h, w))
                       for t in np.arange(cfg.nt) - cfg.nt // 2])
    ex, ey = energy.spatial_energy(energy.temporal(frames, cfg), cfg, rows=[40], cols=[40])
    e = ex[:, 0, 0].reshape(len(cfg.ft), len(cfg.fs))[:, cfg.fs.index(fs)]
    assert cfg.ft[np.argmax(e)] == pytest.approx(-fs * v)
    assert ey[:, 0, 0].sum() < 1e-6 * ex[:, 0, 0].sum()  # no vertical structure


def test_voting_weights_peak_where_fs_v_plus_ft_is_zero():
    cfg = DEFAULT
    w = voting_weights(cfg)
    for i, (fs, ft) in enumerate(cfg.feature_freqs):
        best = cfg.vote_speeds[np.argmax(w[i])]
        target = -ft / fs
        if abs(target) <= cfg.vote_range:
            assert best == pytest.approx(target, abs=cfg.vote_step / 2 + 1e-9)
    # A lone energy unit votes for its own tuned speed.
    e = np.zeros(cfg.n_features)
    e[list(map(tuple, cfg.feature_freqs)).index((0.1, -0.2))] = 1.0
    assert vote(e[None], cfg)[0] == pytest.approx(2.0)


def test_divergence_of_known_expansion():
    a = 0.03
    y, x = np.mgrid[0:30, 0:40].astype(float)
    ok = np.ones((30, 40), bool)
    div, valid = ttc.divergence(a * (x - 19.5), a * (y - 14.5), ok, ok)
    assert np.allclose(div[1:-1, 1:-1], 2 * a)
    assert not valid[0].any() and not valid[:, -1].any() and valid[1:-1, 1:-1].all()


def test_divergence_invalid_if_any_neighbour_invalid():
    ok = np.ones((9, 9), bool)
    vx = np.zeros((9, 9))
    bad = ok.copy()
    bad[4, 5] = False  # used by (4, 4) through vx(x+1)
    _, valid = ttc.divergence(vx, vx, bad, ok)
    assert not valid[4, 4] and not valid[4, 6]  # both use vx(4, 5)
    assert valid[3, 5] and valid[5, 5]  # vx at (4,5) is not used by these pixels


def test_box_sum_matches_brute_force():
    rng = np.random.default_rng(4)
    a = rng.normal(size=(12, 15))
    n = 5
    p = np.pad(a, 2)
    ref = np.array([[p[i:i + n, j:j + n].sum() for j in range(15)] for i in range(12)])
    assert np.allclose(ttc.box_sum(a, n), ref)


def test_quarter_rule():
    cfg = small_config()  # smooth window 9x9 = 81, at most 20 invalid
    n = cfg.smooth
    assert cfg.max_invalid == 20
    div = np.full((n, n), 0.1)
    ok = np.ones((n, n), bool)
    ok.flat[:20] = False
    s, valid = ttc.smooth(div, ok, cfg)
    assert valid[n // 2, n // 2] and s[n // 2, n // 2] == pytest.approx(0.1)
    ok.flat[20] = False
    _, valid = ttc.smooth(div, ok, cfg)
    assert not valid[n // 2, n // 2]


def test_ttc_of_known_looming():
    """Divergence 2a per frame gives TTC 1/a frames, less the filter latency."""
    cfg = DEFAULT
    true_ttc = 2.0  # s, at the centre frame of the temporal window
    a = 1.0 / (true_ttc * cfg.fps)
    t = ttc.ttc_seconds(np.array([2 * a, -0.01, 0.0]), np.array([True, True, False]), cfg)
    assert t[0] == pytest.approx(true_ttc - cfg.latency / cfg.fps)
    assert t[1] == math.inf and math.isnan(t[2])
    assert ttc.global_ttc(np.array([1.0, np.inf, np.nan]), cfg) == pytest.approx(3.0)


def test_config_roundtrip_through_dict():
    cfg = DEFAULT.replace(sigma_s=6.5, feature="normalized")
    assert Config.from_dict(cfg.describe()) == cfg


def test_mean_divergence_ttc():
    cfg = DEFAULT
    div = np.array([0.01, 0.03, 5.0])
    ok = np.array([True, True, False])
    expect = (2.0 / 0.02 - cfg.latency) / cfg.fps
    assert ttc.mean_div_ttc(div, ok, cfg) == pytest.approx(expect)
    assert math.isnan(ttc.mean_div_ttc(div, ~ok & False, cfg))
    assert math.isnan(ttc.mean_div_ttc(-div, ok, cfg))


def test_heat_map_overlay_leaves_invalid_uncoloured():
    from tauflow.model.io import heat_rgb
    frame = np.full((2, 3), 100, np.uint8)
    t = np.array([[0.2, 5.0, np.nan], [np.inf, 2.0, np.nan]])
    rgb = heat_rgb(frame, t, 0.5, 5.0)
    assert (rgb[:, 2] == 100).all()                      # invalid: the gray frame
    assert rgb[0, 0, 0] > rgb[0, 0, 2]                   # short: red
    assert rgb[0, 1, 2] > rgb[0, 1, 0]                   # long: blue
    assert (rgb[1, 0] == rgb[0, 1]).all()                # receding shows as the 5 s colour
