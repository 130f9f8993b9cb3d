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
    from tauflow.model.data import EVAL_IMAGES
    assert not any(e.lower() in n.lower() for n in f.meta["training_images"] for e in EVAL_IMAGES)
