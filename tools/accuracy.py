"""Accuracy of forests of the core: the Table 1 protocol of the fixed-point model for the
first ``k`` trees of a forest, the energies computed once for all ``k``."""

from __future__ import annotations

import time

import numpy as np

__all__ = ['truncated_forest', 'accuracy']


def truncated_forest(forest, k: int):
    """The first ``k`` trees of ``forest``, with the configuration's ``n_trees = k`` (so
    the shift-add average becomes ``1/k``: :func:`tauflow.model.fixed.average_terms`)."""
    from tauflow.model.forest import Forest
    if not 1 <= k <= forest.n_trees:
        raise ValueError(f"k must be 1..{forest.n_trees}, not {k}")
    cfg = forest.config.replace(n_trees=k)
    n = int(np.max(forest.n_nodes[:k]))
    return Forest(forest.feature[:k, :n], forest.threshold[:k, :n], forest.left[:k, :n],
                  forest.right[:k, :n], forest.value[:k, :n], forest.n_nodes[:k], cfg,
                  dict(forest.meta, truncated_from=int(forest.n_trees)))


class _Shared:
    """DoG and energies of the last window, shared by models that differ only in their
    trees (the first ``k`` of one forest)."""

    def __init__(self, base):
        self.base, self._frames, self._dogs, self._key, self._energies = base, None, None, None, None

    def dogs(self, frames):
        from tauflow.model.fixed import dog
        if frames is not self._frames:
            self._frames, self._dogs = frames, dog(np.asarray(frames), self.base.cfg)
        return self._dogs

    def energies(self, dogs, rows, cols):
        key = (id(dogs), None if rows is None else bytes(np.asarray(rows)),
               None if cols is None else bytes(np.asarray(cols)))
        if key != self._key:
            self._key, self._energies = key, self.base.energies(dogs, rows, cols)
        return self._energies


def _subset_model(cfg, forest, shared):
    """A :class:`~tauflow.model.fixed.FixedModel` of ``forest`` whose DoG and energies
    come from ``shared`` (:class:`_Shared`)."""
    from tauflow.model.fixed import FixedModel

    class SubsetModel(FixedModel):
        def flow_window(self, frames, rows=None, cols=None):
            return self.flow_from_dogs(shared.dogs(frames), rows, cols)

        def energies(self, dogs, rows=None, cols=None):
            return shared.energies(dogs, rows, cols)

    return SubsetModel(cfg, forest)


def accuracy(forest, ks, images=None, log=print) -> dict[int, dict]:
    """Table 1 protocol (``tauflow eval flow``: 12 Middlebury images, four patterns,
    every 10th pixel) of the fixed-point model with the first ``k`` trees of ``forest``,
    for each ``k`` in ``ks``; the energies are computed once per sequence for all ``k``.
    Returns ``k -> {"global": MAE, pattern: MAE}``."""
    from tauflow.model import evaluate
    from tauflow.model.fixed import FixedModel
    base = FixedModel(forest.config, forest)
    shared = _Shared(base)
    models = {}
    for k in ks:
        f = truncated_forest(forest, k)
        models[f"{k} trees"] = _subset_model(f.config, f, shared)
    imgs = evaluate.EVAL_IMAGES if images is None else images
    t0 = time.monotonic()
    res = evaluate.evaluate_flow(models, forest.config, images=imgs, jobs=1, progress=False)
    log(f"  Table 1 protocol, {len(ks)} forests, {len(imgs)} images: "
        f"{time.monotonic() - t0:.0f} s")
    out = {}
    for k in ks:
        per = res["models"][f"{k} trees"]
        out[k] = {p: per[p]["mae"] for p in per}
    return out
