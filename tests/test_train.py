"""Training samples are computed exactly as the evaluation computes flow features."""

import numpy as np
import pytest

from tauflow.model import data, energy, sequences, train
from tauflow.model.config import DEFAULT

PAD = 150


@pytest.fixture(scope="module")
def img():
    return data.validation_images(1)[0][1]


@pytest.fixture(scope="module")
def coeffs(img):
    return np.pad(sequences._coeffs(img), PAD, mode="symmetric")


def _crop(frames, py, px, r=40):
    return frames[:, py - r: py + r + 1, px - r: px + r + 1]


def test_translated_patches_equal_the_sequence(img, coeffs):
    seq = sequences.translation(img, 3.3, -7.9, 15)
    p = train.translated_patches(coeffs, PAD, 60, 200, 3.3, -7.9, 40, 15)
    assert np.array_equal(p, _crop(seq.frames, 60, 200))


@pytest.mark.parametrize("kind", ["looming", "rotation", "translation"])
def test_affine_patches_equal_the_sequences(img, coeffs, kind):
    cy, cx = (img.shape[0] - 1) / 2, (img.shape[1] - 1) / 2
    py, px = 100, 200
    if kind == "looming":
        a, w = 0.03, 0.0
        seq, v0 = sequences.looming(img, a, 15), (a * (px - cx), a * (py - cy))
    elif kind == "rotation":
        a, w = 0.0, 0.02
        seq, v0 = sequences.rotation(img, w, 15), (-w * (py - cy), w * (px - cx))
    else:
        a, w = 0.0, 0.0
        seq, v0 = sequences.translation(img, 2.5, -1.0, 15), (2.5, -1.0)
    assert np.allclose(seq.flow[:, py, px], v0)
    p = train.affine_patches(coeffs, PAD, py, px, v0, a, w, 40, 15)
    assert np.array_equal(p, _crop(seq.frames, py, px))


def test_patch_features_equal_full_frame_features(img, coeffs):
    cfg = DEFAULT.replace(train_noise=0.0, train_flicker=0.0)   # clean frames: the camera below
    pts = np.array([[100, 100], [120, 200], [60, 50], [150, 250]])
    fx, fy = train.patch_features(coeffs, PAD, pts, 3.2, -1.5, cfg)
    seq = sequences.translation(img, 3.2, -1.5, cfg.nt)
    it = energy.temporal(energy.dog(energy.to_float(seq.frames), cfg), cfg)
    ex, ey = energy.spatial_energy(it, cfg, rows=pts[:, 0], cols=pts[:, 1])
    i = np.arange(len(pts))
    assert np.allclose(ex[:, i, i].T, fx, rtol=1e-9, atol=1e-15)
    assert np.allclose(ey[:, i, i].T, fy, rtol=1e-9, atol=1e-15)


def test_training_images_exclude_the_evaluation_images():
    names = [n for n, _ in data.training_images(DEFAULT.train_images)]
    assert len(names) == DEFAULT.train_images == len(set(names))
    assert not any(e.lower() in n.lower() for n in names for e in data.EVAL_IMAGES)
    val = [n for n, _ in data.validation_images(12)]
    assert not set(val) & set(names)


def test_camera_effects_are_sensor_noise_per_stack(img, coeffs):
    """With ``train_noise``/``train_flicker`` each patch stack goes through
    ``sequences.sensor_noise`` with its own sigma and seed drawn from the chunk's
    generator; at 0 the frames are untouched and the generator not drawn from (so the
    clean training set is the one of before)."""
    frames = np.stack([train.translated_patches(coeffs, PAD, 80 + 10 * k, 150, 2.0, 1.0, 40, 15)
                       for k in range(3)])
    clean = DEFAULT.replace(train_noise=0.0, train_flicker=0.0)
    rng = np.random.default_rng(5)
    assert train._camera(frames, rng, clean) is frames
    assert rng.uniform() == np.random.default_rng(5).uniform()
    cfg = DEFAULT.replace(train_noise=6.0, train_flicker=0.05)
    got = train._camera(frames, np.random.default_rng(7), cfg)
    rng = np.random.default_rng(7)
    sig, seeds = rng.uniform(0, 6.0, 3), rng.integers(0, 2**63, 3)
    for f, g, s, k in zip(frames, got, sig, seeds):
        assert np.array_equal(g, sequences.sensor_noise(f, float(s), 0.05, int(k)))
        assert not np.array_equal(g, f)
    assert got.dtype == np.uint8 and got.shape == frames.shape
    with pytest.raises(ValueError, match="random generator"):
        train._camera(frames, None, cfg)


def test_camera_settings_are_checked():
    for bad in ({"train_noise": -1.0}, {"train_flicker": 1.0}, {"train_noise": float("inf")}):
        with pytest.raises(ValueError, match="train_noise"):
            DEFAULT.replace(**bad)


def test_clean_training_set_key_ignores_the_camera_fields(monkeypatch):
    """A clean configuration's cache key does not carry the camera fields (the sets
    cached before they existed stay valid); a camera setting changes it."""
    clean = DEFAULT.replace(train_noise=0.0, train_flicker=0.0)
    key = train._set_key(clean, 0)
    assert key != train._set_key(clean.replace(train_noise=2.0), 0)
    assert key != train._set_key(clean.replace(train_flicker=0.05), 0)
    assert train._set_key(DEFAULT, 0) != key
    # A configuration without the fields (as before they existed) has the same key.
    cls = type(clean)
    full = cls.describe
    monkeypatch.setattr(cls, "describe", lambda self: {
        k: v for k, v in full(self).items() if k not in ("train_noise", "train_flicker")})
    assert train._set_key(clean, 0) == key
