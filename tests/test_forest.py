"""Forest conversion, traversal and file format."""

import numpy as np
import pytest
from sklearn.ensemble import RandomForestRegressor

from tauflow.model.config import DEFAULT, small_config
from tauflow.model.forest import Forest, ForestError, load_default


@pytest.fixture(scope="module")
def fitted():
    cfg = small_config()
    rng = np.random.default_rng(0)
    X = rng.lognormal(size=(3000, cfg.n_inputs)).astype(np.float64)
    y = np.log(X[:, 0]) - 0.5 * X[:, 3] + rng.normal(scale=0.1, size=3000)
    m = RandomForestRegressor(n_estimators=cfg.n_trees, max_leaf_nodes=cfg.max_splits + 1,
                              max_depth=cfg.max_depth, random_state=0).fit(X, y)
    return cfg, m, Forest.from_sklearn(m, cfg), rng.lognormal(size=(500, cfg.n_inputs))


def test_traversal_reproduces_sklearn(fitted):
    cfg, m, f, Xt = fitted
    assert np.array_equal(f.predict(Xt), m.predict(Xt))


def test_bounds_of_converted_trees(fitted):
    cfg, m, f, _ = fitted
    assert (f.n_splits() <= cfg.max_splits).all() and (f.depths() <= cfg.max_depth).all()
    assert list(f.depths()) == [e.get_depth() for e in m.estimators_]
    assert list(f.n_splits()) == [e.tree_.node_count // 2 for e in m.estimators_]


def test_boosted_trees_average_to_the_boosted_sum():
    """A histogram-boosted regressor converted by ``from_boosted``: the mean of the
    leaves (what the engines compute) is scikit-learn's prediction, and the trees keep
    the hardware's bounds."""
    from sklearn.ensemble import HistGradientBoostingRegressor

    cfg = small_config(forest_kind="boosted")
    rng = np.random.default_rng(1)
    X = rng.lognormal(size=(4000, cfg.n_inputs)).astype(np.float32)
    y = 3 * np.log(X[:, 0]) - 0.5 * X[:, 3] + 1.5 + rng.normal(scale=0.1, size=4000)
    m = HistGradientBoostingRegressor(learning_rate=0.3, max_iter=cfg.n_trees,
                                      max_leaf_nodes=cfg.max_splits + 1,
                                      max_depth=cfg.max_depth, early_stopping=False,
                                      random_state=0).fit(X, y)
    f = Forest.from_boosted(m, cfg)
    f.check()
    Xt = rng.lognormal(size=(500, cfg.n_inputs)).astype(np.float32)
    want = m.predict(Xt)
    assert np.allclose(f.predict(Xt), want, rtol=0, atol=1e-9)
    assert np.allclose(f.predict_fast(Xt), want, rtol=0, atol=1e-9)
    # Not the plain sum or mean of the trees' own values: the initial prediction and the
    # factor n_trees are in the leaves.
    assert abs(f.meta["initial_prediction"] - y.mean()) < 1e-6
    assert np.abs(want).max() > 1 and not np.allclose(f.predict(Xt) / cfg.n_trees, want)


def test_file_roundtrip(fitted, tmp_path):
    cfg, _, f, Xt = fitted
    f.save(tmp_path / "f.npz")
    g = Forest.load(tmp_path / "f.npz")
    assert g.config == cfg
    assert np.array_equal(g.predict(Xt), f.predict(Xt))


def test_bad_forest_files(tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ForestError):
        Forest.load(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", format="something-else", version=1)
    with pytest.raises(ForestError, match="not a tauflow forest"):
        Forest.load(tmp_path / "other.npz")


def test_too_deep_forest_is_refused(fitted, tmp_path):
    cfg, _, f, _ = fitted
    f.config = cfg.replace(max_depth=2)
    with pytest.raises(ForestError, match="deeper"):
        f.check()


def test_shipped_default_forest_meets_the_paper_bounds():
    f = load_default(DEFAULT)
    assert f.n_trees == 20
    assert f.n_splits().max() <= 500 and f.depths().max() <= 11
    assert f.meta["n_samples"] == DEFAULT.train_samples
    assert f.meta["forest_kind"] == DEFAULT.forest_kind == "boosted"
    # No leaf saturates in the node word's leaf format (a boosted forest's leaves are
    # n_trees times a tree's value).
    leaves = f.value[f.feature < 0]
    lsb = DEFAULT.fx.leaf.lsb
    assert DEFAULT.fx.leaf.min * lsb < leaves.min() and leaves.max() < DEFAULT.fx.leaf.max * lsb
    assert np.abs(leaves).max() > 16        # beyond the flow format: the wider leaf is needed
    from tauflow.model.data import EVAL_IMAGES
    assert not any(e.lower() in n.lower() for n in f.meta["training_images"] for e in EVAL_IMAGES)
