"""The evaluation's own analyses, on the small configuration (fast)."""

import numpy as np

from tauflow.model import data, evaluate
from tauflow.model.pipeline import FloatModel
from tauflow.model.sequences import translation
from tauflow.model.train import small_forest


def test_perpendicular_errors_pool_the_views():
    """Each (vx, vy) row pools |vx_est - vx| and the bias over the views' sample grids
    where the horizontal channel is valid: the same numbers as one view at a time."""
    forest = small_forest()
    cfg = forest.config.replace(image_size=(60, 80))
    model = FloatModel(cfg, forest)
    views = dict(data.validation_images(2, size=cfg.image_size))
    res = evaluate.perpendicular_errors(model, cfg, views, vxs=(1.0,), vys=(0.0, 1.5), step=5)
    assert [(r["vx"], r["vy"]) for r in res] == [(1.0, 0.0), (1.0, 1.5)]
    for r in res:
        errs = []
        for img in views.values():
            rows, cols = evaluate.sample_grid(cfg, img.shape, 5)
            ex, _, ok, _ = model.flow_window(translation(img, 1.0, r["vy"], cfg.nt).frames,
                                             rows, cols)
            errs.append((ex - 1.0)[ok])
        e = np.concatenate(errs)
        assert r["n"] == e.size > 10
        assert np.isclose(r["mae"], np.abs(e).mean()) and np.isclose(r["bias"], e.mean())
