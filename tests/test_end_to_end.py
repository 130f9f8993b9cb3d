"""Small-configuration end to end: train a forest, then recover known motions."""

import numpy as np
import pytest

from tauflow.model import data, sequences, train
from tauflow.model.config import DEFAULT, small_config
from tauflow.model.pipeline import FloatModel


@pytest.fixture(scope="module")
def small():
    cfg = small_config(train_speed=2.0)
    forest = train.train_forest(cfg, seed=0, jobs=1, progress=False)
    img = data.validation_images(1)[0][1][60:140, 80:200]
    return cfg, forest, img


def test_training_is_deterministic(small):
    cfg, forest, _ = small
    X1, y1, _ = train.training_set(cfg.replace(train_samples=300), seed=3, jobs=1, progress=False)
    X2, y2, _ = train.training_set(cfg.replace(train_samples=300), seed=3, jobs=2, progress=False)
    assert np.array_equal(X1, X2) and np.array_equal(y1, y2)
    assert (forest.depths() <= cfg.max_depth).all() and (forest.n_splits() <= cfg.max_splits).all()


@pytest.mark.parametrize("vx,vy", [(1.0, -0.5), (-0.8, 0.8)])
def test_recovers_translation(small, vx, vy):
    cfg, forest, img = small
    model = FloatModel(cfg, forest)
    seq = sequences.translation(img, vx, vy, cfg.nt)
    ex, ey, ok_x, ok_y = model.flow_window(seq.frames)
    assert ok_x.mean() > 0.5 and ok_y.mean() > 0.5
    assert not ok_x[: cfg.margin].any() and not ok_x[:, -cfg.margin:].any()
    assert abs(np.median(ex[ok_x]) - vx) < 0.25
    assert abs(np.median(ey[ok_y]) - vy) < 0.25


def test_streaming_run_gives_positive_divergence_for_looming(small):
    cfg, forest, img = small
    model = FloatModel(cfg, forest)
    rate = 0.02
    seq = sequences.looming(img, rate, cfg.nt + 2)
    out = list(model.run(seq.frames))
    assert [r.frame for r in out] == [cfg.nt - 1, cfg.nt, cfg.nt + 1]
    r = out[0]
    d = r.div[r.div_ok]
    assert d.size > 100
    assert 0.5 * 2 * rate < np.median(d) < 1.5 * 2 * rate
    assert np.isnan(r.ttc[~r.div_valid]).all()


@pytest.mark.parametrize("v", [0.6, -2.5])
def test_voting_method_recovers_translation(v):
    """The paper's configuration (the small one's 6 energies are too few to vote well)."""
    cfg = DEFAULT
    img = data.validation_images(1)[0][1][40:160, 60:220]
    model = FloatModel(cfg, None, "voting")
    seq = sequences.translation(img, v, 0.0, cfg.nt)
    ex, _, ok_x, _ = model.flow_window(seq.frames)
    assert ok_x.sum() > 1000
    assert abs(np.median(ex[ok_x]) - v) < 0.15
