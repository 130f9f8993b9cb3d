"""Sequence generators: the motion they draw is the flow they report."""

import numpy as np
import pytest

from tauflow.model import sequences


@pytest.fixture(scope="module")
def img():
    rng = np.random.default_rng(5)
    from scipy import ndimage
    return ndimage.gaussian_filter(rng.uniform(0, 255, (60, 80)), 2.0) * 3 - 200


def test_integer_translation_is_an_exact_shift(img):
    s = sequences.translation(img, 2.0, -1.0, 5)
    assert s.frames.dtype == np.uint8 and s.frames.shape == (5, 60, 80)
    # Frame t+1 is frame t moved 2 right, 1 up.
    assert np.array_equal(s.frames[3][0:-2, 2:], s.frames[2][1:-1, :-2])
    assert np.all(s.flow[0] == 2.0) and np.all(s.flow[1] == -1.0)


def test_centre_frame_is_the_image(img):
    for s in (sequences.translation(img, 3.3, 0.7, 7), sequences.rotation(img, 0.02, 7),
              sequences.looming(img, 0.03, 7)):
        assert np.array_equal(s.frames[3], sequences.to_uint8(img))


def test_rotation_and_looming_flow_fields():
    h, w = 21, 31
    r = sequences.rotation(np.zeros((h, w)), 0.1, 3)
    assert r.flow[:, 10, 15] == pytest.approx([0, 0])
    assert r.flow[:, 10, 25] == pytest.approx([0, 1.0])  # right of centre moves down
    lo = sequences.looming(np.zeros((h, w)), 0.02, 3)
    assert lo.flow[:, 0, 0] == pytest.approx([-0.3, -0.2])


def test_looming_moves_a_point_as_its_flow_says():
    img = np.zeros((101, 101))
    img[50, 80] = 255.0  # a bright dot 30 px right of the centre
    from scipy import ndimage
    img = ndimage.gaussian_filter(img, 1.5)
    s = sequences.looming(img, 0.05, 3)
    # Centroid of the dot in the last frame: 30 * exp(0.05) right of the centre.
    f = s.frames[2].astype(float)
    x = (f.sum(0) * np.arange(101)).sum() / f.sum()
    assert x - 50 == pytest.approx(30 * np.exp(0.05), abs=0.15)


def test_ttc_looming_labels_and_geometry(img):
    s = sequences.ttc_looming(img, shape=(60, 80), inner=(30, 40), ttc0=1.0, fps=10)
    assert len(s.frames) == 10
    assert s.ttc == pytest.approx(1.0 - np.arange(10) / 10)
    # The first frame: image in the middle, flat gray around it.
    assert np.all(s.frames[0][:14] == 128) and np.all(s.frames[0][:, :19] == 128)
    assert s.frames[0][15:45, 20:60].std() > 5
    # Divergence per frame is 2 / (TTC in frames).
    f = s.flow[5]
    assert (f[0, 0, 1] - f[0, 0, 0]) == pytest.approx(1.0 / (s.ttc[5] * 10))


def test_sensor_noise():
    """Flicker scales each frame by one factor within 1 +- f; noise has the asked
    standard deviation; both deterministic for a seed; values rounded and clipped."""
    from tauflow.model.sequences import sensor_noise
    frames = np.full((40, 60, 80), 100, np.uint8)
    fl = sensor_noise(frames, 0.0, 0.05, seed=3)
    gains = fl.reshape(40, -1).astype(float) / 100
    assert (gains.min(axis=1) == gains.max(axis=1)).all()          # one factor a frame
    assert 0.95 - 0.01 <= gains.min() and gains.max() <= 1.05 + 0.01
    assert gains.std() > 0.02                                       # and it does vary
    n = sensor_noise(frames, 4.0, 0.0, seed=3).astype(float)
    assert abs(n.std() - 4.0) < 0.1 and abs(n.mean() - 100) < 0.1
    assert np.array_equal(sensor_noise(frames, 4.0, 0.05, seed=7), sensor_noise(frames, 4.0, 0.05, seed=7))
    assert not np.array_equal(sensor_noise(frames, 4.0, 0.05, seed=7), sensor_noise(frames, 4.0, 0.05, seed=8))
    hi = sensor_noise(np.full((2, 8, 8), 254, np.uint8), 6.0, 0.05, seed=0)
    assert hi.dtype == np.uint8 and hi.max() == 255                  # clipped, not wrapped
    assert np.array_equal(sensor_noise(frames, 0.0, 0.0), frames)
    with pytest.raises(ValueError):
        sensor_noise(frames, -1.0)
