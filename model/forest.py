"""Random-forest regressor of speed from motion energy: training, file format, traversal.

Forest file (``.npz``, ``format = "tauflow-forest"``, ``version = 1``)
-------------------------------------------------------------------------
``feature``   (T, N) int16   feature index of a split node, -1 at a leaf
``threshold`` (T, N) float64 go left when ``float32(x[feature]) <= threshold``
``left``, ``right`` (T, N) int16  child node indices (-1 at a leaf); node 0 is the root
``value``     (T, N) float64 leaf prediction, speed in pixels/frame
``n_nodes``   (T,)  int32    nodes used by each tree (the rest is padding)
``config``    JSON of the :class:`~tauflow.model.config.Config` the forest was trained for
``meta``      JSON: seed, sample count, training images, library versions

The same trees serve both channels (the vertical channel's features are the horizontal
ones of the transposed image).  ``Forest.predict`` walks the trees level by level exactly
as scikit-learn does (float32 features), so it reproduces ``RandomForestRegressor``.
:class:`CompiledTrees` makes the same walk in compiled code on pre-order copies of the
trees (the streaming models' path, :func:`Forest.predict_fast`), :class:`SklearnTrees`
with scikit-learn's (the previous stream's); ``Forest.predict`` stays as the reference
both are tested against.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import Config

__all__ = ["Forest", "ForestError", "CompiledTrees", "SklearnTrees", "FORMAT", "VERSION", "check_trees",
           "default_forest_path", "load_default"]

FORMAT = "tauflow-forest"
VERSION = 1


class ForestError(ValueError):
    """A forest file that is not one, or does not fit the configuration."""


def _kept(cls, trees, key: str):
    """``cls`` built from ``trees``' node arrays once, and kept on ``trees`` as ``key``."""
    c = trees.__dict__.get(key)
    if c is None:
        c = trees.__dict__[key] = cls(trees.feature, trees.threshold, trees.left,
                                      trees.right, trees.n_nodes, trees.config.n_inputs)
    return c


#: The deepest trees :meth:`CompiledTrees.leaf_sum` walks in the heap layout (``2**D``
#: leaves a tree kept; the hardware's trees are at most 11 deep)
HEAP_DEPTH = 12


class CompiledTrees:
    """The trees in flat pre-order arrays, walked by compiled code
    (:func:`~tauflow.model.kernels.forest_walk`, :func:`~tauflow.model.kernels.forest_sum`).

    ``feature`` (-1 at a leaf), ``threshold`` (float64), ``left``, ``right``: ``(T, N)``
    node arrays in the forest file's layout; ``n_nodes`` per tree.  Each tree is
    renumbered in pre-order (a split's left child is the next node, so the walk loads one
    child index), and its thresholds become float32: the largest float32 not above the
    float64 threshold, so that for every float32 feature ``x <= t32`` exactly when
    ``x <= threshold``.  The walk goes left when ``float32(x[feature]) <= threshold``
    (the comparison scikit-learn and :meth:`Forest.leaf_index` make; a NaN feature goes
    right in all three), so :meth:`apply` returns :meth:`Forest.leaf_index`'s node
    indices (mapped back from pre-order).  Integer feature codes and thresholds below
    ``2**24`` in magnitude (the fixed-point model's 24-bit words) are exact in float32
    and float64, so the same walk serves :class:`~tauflow.model.nodemem.QuantForest`.

    :meth:`leaf_sum` walks a second layout when no tree is deeper than
    :data:`HEAP_DEPTH`: every tree as a complete binary tree of the deepest tree's
    depth ``D`` (heap order; below a shallower leaf, padding nodes whose subtrees all end
    in copies of it), walked without branches
    (:func:`~tauflow.model.kernels.forest_sum_heap`): the same leaves, ``2**D - 1``
    nodes and ``2**D`` leaves a tree.
    """

    @classmethod
    def of(cls, trees) -> "CompiledTrees":
        """The compiled walk of ``trees`` (a :class:`Forest` or a
        :class:`~tauflow.model.nodemem.QuantForest`), built once and kept on it."""
        return _kept(cls, trees, "_compiled")

    def __init__(self, feature, threshold, left, right, n_nodes, n_features: int):
        T = len(n_nodes)
        self.size = size = int(max(n_nodes)) if T else 1
        self.n_features = int(n_features)
        #: ``order[t, k]``: the node index of tree ``t``'s ``k``-th node in pre-order
        self.order = np.zeros((T, size), dtype=np.int64)
        feat = np.full((T, size), -1, dtype=np.int32)
        thr = np.zeros((T, size), dtype=np.float32)
        nxt = np.zeros((T, size), dtype=np.int32)       # right child's pre-order position
        for t in range(T):
            order = _pre_order(feature[t], left[t], right[t], int(n_nodes[t]))
            pos = np.zeros(size, dtype=np.int64)
            pos[order] = np.arange(len(order))
            n = len(order)
            self.order[t, :n] = order
            f = np.asarray(feature[t])[order]
            split = f >= 0
            feat[t, :n] = np.where(split, f, -1)
            thr[t, :n] = np.where(split, _f32_floor(np.asarray(threshold[t], np.float64)[order]),
                                  0)
            nxt[t, :n] = np.where(split, pos[np.maximum(np.asarray(right[t])[order], 0)], 0)
        self.feat, self.thr, self.right = feat.ravel(), thr.ravel(), nxt.ravel()
        self.heap = self._heap(feat, thr, nxt)
        self._values = (None, None, None)

    @staticmethod
    def _heap(feat, thr, nxt):
        """``(depth, feature, threshold, leaf)`` of the heap layout (``leaf[t, k]``: the
        pre-order position of tree ``t``'s ``k``-th leaf from the left), or None when a
        tree is deeper than :data:`HEAP_DEPTH`."""
        T = feat.shape[0]
        pos = np.zeros((T, 1), np.int64)              # the pre-order nodes of one level
        rows = np.arange(T)[:, None]
        hf, ht = [], []
        depth = 0
        while (feat[rows, pos] >= 0).any():
            if depth == HEAP_DEPTH:
                return None
            f = feat[rows, pos]
            split = f >= 0
            hf.append(np.where(split, f, 0))
            ht.append(np.where(split, thr[rows, pos], np.float32(np.inf)))
            # children side by side: left (the next node), right; a leaf stays itself
            pos = np.stack([np.where(split, pos + 1, pos), np.where(split, nxt[rows, pos], pos)],
                           axis=-1).reshape(T, -1)
            depth += 1
        if depth == 0:
            return None
        ftype = np.min_scalar_type(max(int(feat.max()), 0))      # uint8 for 100 features
        return (depth, np.ascontiguousarray(np.concatenate(hf, axis=1), ftype),
                np.ascontiguousarray(np.concatenate(ht, axis=1), np.float32), pos)

    def _x(self, x: np.ndarray, by_feature: bool) -> np.ndarray:
        """``x`` as the walk reads it: float32 ``(features, n)``, C order."""
        x = np.asarray(x)
        if x.ndim != 2 or x.shape[0 if by_feature else 1] < self.n_features:
            want = f"({self.n_features}, n)" if by_feature else f"(n, {self.n_features})"
            raise ValueError(f"features: expected {want}, got {x.shape}")
        return np.ascontiguousarray(x if by_feature else x.T, dtype=np.float32)

    def apply(self, x: np.ndarray, by_feature: bool = False) -> np.ndarray:
        """``(T, n)`` leaf node of each tree for the rows of ``x`` ``(n, features)``
        (``by_feature``: for the columns of ``x`` ``(features, n)``, the layout the walk
        reads, taken without a copy when float32 and C-ordered)."""
        from .kernels import forest_walk

        x = self._x(x, by_feature)
        node = np.zeros((len(self.order), x.shape[1]), dtype=np.int64)
        if x.shape[1]:
            forest_walk(x, self.feat, self.thr, self.right, self.size, node)
        return np.take_along_axis(self.order, node, axis=1)

    def leaf_sum(self, x: np.ndarray, value: np.ndarray, by_feature: bool = False
                 ) -> np.ndarray:
        """``(n,)`` sum over the trees, in tree order, of ``value[t, leaf]`` (``value``
        ``(T, N)``: float64 leaf values or integer leaf codes; the sum has its dtype) at
        the leaf each tree reaches for the rows of ``x`` (``by_feature``: columns, as
        :meth:`apply`): :meth:`apply` followed by the gather and ``sum(axis=0)``, bit for
        bit (NumPy adds the rows of a ``(T, n)`` array in order), without the ``(T, n)``
        arrays."""
        from .kernels import forest_sum, forest_sum_heap

        key, flat, heap = self._values
        if key is not value:                   # one tuple: safe for two threads at once
            pre = np.take_along_axis(value, self.order, axis=1)
            flat = pre.ravel()
            heap = None if self.heap is None else np.ascontiguousarray(
                np.take_along_axis(pre, self.heap[3], axis=1))
            self._values = (value, flat, heap)
        x = self._x(x, by_feature)
        out = np.zeros(x.shape[1], dtype=value.dtype)
        if not x.shape[1]:
            return out
        if heap is None:
            forest_sum(x, self.feat, self.thr, self.right, self.size, flat, out)
        else:
            depth, feat, thr, _ = self.heap
            forest_sum_heap(x, feat, thr, depth, heap, out)
        return out


class SklearnTrees:
    """The trees as scikit-learn ``Tree`` objects, walked by its compiled code: the walk
    the streaming models used before :class:`CompiledTrees` (the previous stream,
    ``Stream(fast=False)``, and the benchmark's baseline keep it), and a third walk the
    tests hold the other two to.  :meth:`apply` as :meth:`CompiledTrees.apply`."""

    @classmethod
    def of(cls, trees) -> "SklearnTrees":
        """As :meth:`CompiledTrees.of`."""
        return _kept(cls, trees, "_sklearn")

    def __init__(self, feature, threshold, left, right, n_nodes, n_features: int):
        from sklearn.tree._tree import NODE_DTYPE, TREE_LEAF, TREE_UNDEFINED, Tree

        self.trees = []
        for t in range(len(n_nodes)):
            n = int(n_nodes[t])
            split = np.asarray(feature[t, :n]) >= 0
            nodes = np.zeros(n, dtype=NODE_DTYPE)
            nodes["left_child"] = np.where(split, left[t, :n], TREE_LEAF)
            nodes["right_child"] = np.where(split, right[t, :n], TREE_LEAF)
            nodes["feature"] = np.where(split, feature[t, :n], TREE_UNDEFINED)
            nodes["threshold"] = np.where(split, np.asarray(threshold[t, :n], np.float64),
                                          float(TREE_UNDEFINED))
            tree = Tree(int(n_features), np.array([1], dtype=np.intp), 1)
            tree.__setstate__({"max_depth": n, "node_count": n, "nodes": nodes,
                               "values": np.zeros((n, 1, 1))})
            self.trees.append(tree)

    def apply(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float32)
        if not x.shape[0]:
            return np.zeros((len(self.trees), 0), dtype=np.int64)
        return np.stack([t.apply(x) for t in self.trees])


def _pre_order(feature, left, right, n: int) -> np.ndarray:
    """The node indices of one tree (``n`` nodes, root 0) in pre-order: each split, then
    its left subtree, then its right."""
    out, stack = [], [0]
    while stack and len(out) <= n:
        i = stack.pop()
        out.append(i)
        if feature[i] >= 0:
            stack.append(int(right[i]))
            stack.append(int(left[i]))
    if len(out) != n or len(set(out)) != n:
        raise ForestError(f"a tree's {n} nodes are not one tree from node 0")
    return np.asarray(out, dtype=np.int64)


def _f32_floor(t: np.ndarray) -> np.ndarray:
    """The largest float32 not above each float64 ``t`` (for a float32 ``x``, ``x <= t``
    exactly when ``x <=`` this)."""
    with np.errstate(over="ignore"):
        f = t.astype(np.float32)
    return np.where(f.astype(np.float64) > t, np.nextafter(f, np.float32(-np.inf)), f)


@dataclass
class Forest:
    feature: np.ndarray
    threshold: np.ndarray
    left: np.ndarray
    right: np.ndarray
    value: np.ndarray
    n_nodes: np.ndarray
    config: Config
    meta: dict

    @property
    def n_trees(self) -> int:
        return self.feature.shape[0]

    def depths(self) -> np.ndarray:
        """Depth (split nodes on the longest root-to-leaf path) of each tree."""
        out = []
        for t in range(self.n_trees):
            depth = np.zeros(self.n_nodes[t], dtype=int)
            for n in range(self.n_nodes[t]):  # children always follow parents (preorder)
                if self.feature[t, n] >= 0:
                    depth[self.left[t, n]] = depth[self.right[t, n]] = depth[n] + 1
            out.append(depth.max())
        return np.array(out)

    def n_splits(self) -> np.ndarray:
        return (self.feature >= 0).sum(axis=1)

    def leaf_index(self, x: np.ndarray) -> np.ndarray:
        """(T, n) leaf node reached in each tree by each row of ``x`` (n, features)."""
        x = np.asarray(x, dtype=np.float32)
        n = x.shape[0]
        t = np.arange(self.n_trees)[:, None]
        rows = np.arange(n)[None, :]
        node = np.zeros((self.n_trees, n), dtype=np.int64)
        for _ in range(int(self.depths().max()) + 1 if n else 0):
            f = self.feature[t, node]
            split = f >= 0
            if not split.any():
                break
            xv = x[rows, np.maximum(f, 0)]
            go_left = xv <= self.threshold[t, node]
            child = np.where(go_left, self.left[t, node], self.right[t, node])
            node = np.where(split, child, node)
        return node

    def tree_values(self, x: np.ndarray) -> np.ndarray:
        """(T, n) prediction of each tree."""
        node = self.leaf_index(x)
        return self.value[np.arange(self.n_trees)[:, None], node]

    def predict(self, x: np.ndarray) -> np.ndarray:
        return self.tree_values(x).mean(axis=0)

    def compiled(self) -> CompiledTrees:
        """The trees for the compiled walk (:class:`CompiledTrees`; built once per forest)."""
        return CompiledTrees.of(self)

    def predict_fast(self, x: np.ndarray, by_feature: bool = False) -> np.ndarray:
        """:meth:`predict`, bit for bit, by the compiled walk: the leaves summed in tree
        order, then divided by the tree count, as ``mean(axis=0)`` (``by_feature``: ``x``
        is ``(features, n)``, :meth:`CompiledTrees.apply`)."""
        return self.compiled().leaf_sum(x, self.value, by_feature) / self.n_trees

    # --- conversion and files ------------------------------------------------------
    @classmethod
    def _from_trees(cls, trees: list, config: Config, meta: dict) -> "Forest":
        """A forest from per-tree ``(feature, left, right, threshold, value)`` node arrays
        (feature -1 and children -1 at a leaf), padded to the largest tree."""
        T, size = len(trees), max(len(t[0]) for t in trees)
        feature, left, right = (np.full((T, size), -1, np.int16) for _ in range(3))
        threshold, value = np.zeros((T, size)), np.zeros((T, size))
        for i, arrays in enumerate(trees):
            n = len(arrays[0])
            for dst, src in zip((feature, left, right, threshold, value), arrays):
                dst[i, :n] = src
        nn = np.array([len(t[0]) for t in trees], np.int32)
        return cls(feature, threshold, left, right, value, nn, config, dict(meta or {}))

    @classmethod
    def from_sklearn(cls, model, config: Config, meta: dict | None = None) -> "Forest":
        trees = []
        for e in model.estimators_:
            t, n = e.tree_, e.tree_.node_count
            leaf = t.children_left[:n] < 0
            trees.append((np.where(leaf, -1, t.feature[:n]), t.children_left[:n],
                          t.children_right[:n], np.where(leaf, 0.0, t.threshold[:n]),
                          t.value[:n, 0, 0]))
        return cls._from_trees(trees, config, meta)

    @classmethod
    def from_boosted(cls, model, config: Config, meta: dict | None = None) -> "Forest":
        """A fitted ``HistGradientBoostingRegressor`` (one tree per iteration) as a
        forest whose :meth:`predict`, the mean of the leaves, is the boosted sum: each
        leaf ``T * v + b`` (``v`` the tree's value, which includes the learning rate;
        ``b`` the initial prediction; ``T`` trees).  A split goes left when ``x <=
        threshold``, as in scikit-learn's own walk (no missing values here)."""
        nodes = [p[0].nodes for p in model._predictors]
        base = float(np.ravel(model._baseline_prediction)[0])
        T = len(nodes)
        trees = []
        for t in nodes:
            leaf = t["is_leaf"].astype(bool)
            trees.append((np.where(leaf, -1, t["feature_idx"]),
                          np.where(leaf, -1, t["left"].astype(np.int64)),
                          np.where(leaf, -1, t["right"].astype(np.int64)),
                          np.where(leaf, 0.0, t["num_threshold"]),
                          np.where(leaf, T * t["value"] + base, 0.0)))
        return cls._from_trees(trees, config, dict(meta or {}, initial_prediction=base))

    def save(self, path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path, format=FORMAT, version=VERSION,
            feature=self.feature, threshold=self.threshold, left=self.left,
            right=self.right, value=self.value, n_nodes=self.n_nodes,
            # Formats belong to the build, not to the forest: not stored.
            config=json.dumps({k: v for k, v in self.config.describe().items() if k != "fx"},
                              sort_keys=True),
            meta=json.dumps(self.meta, sort_keys=True),
        )

    @classmethod
    def load(cls, path) -> "Forest":
        """Read a forest file and check it (:meth:`check`); any fault is a
        :class:`ForestError` naming the file, one line."""
        try:
            with np.load(path, allow_pickle=False) as z:
                if "format" not in z.files or str(z["format"]) != FORMAT:
                    raise ForestError("not a tauflow forest file")
                if int(z["version"]) != VERSION:
                    raise ForestError(f"forest format version {int(z['version'])}, "
                                      f"this tauflow reads version {VERSION}")
                stored = json.loads(str(z["config"]))
                stored.pop("fx", None)  # formats are the build's (older files kept them)
                cfg = Config.from_dict(stored)
                f = cls(z["feature"], z["threshold"], z["left"], z["right"], z["value"],
                        z["n_nodes"], cfg, json.loads(str(z["meta"])))
            f.check()
        except ForestError as e:
            raise ForestError(f"{path}: {e}") from None
        except (OSError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile) as e:
            msg = " ".join(str(e).split()) or type(e).__name__
            raise ForestError(f"cannot read forest {path}: {msg}") from None
        return f

    def check(self) -> None:
        """Structural checks (:func:`check_trees`: the bounds the hardware relies on),
        and the value arrays' shapes."""
        for name in ("threshold", "value"):
            if np.shape(getattr(self, name)) != np.shape(self.feature):
                raise ForestError(f"{name} has shape {np.shape(getattr(self, name))}, "
                                  f"feature {np.shape(self.feature)}")
        check_trees(self.feature, self.left, self.right, self.n_nodes, self.config)


def check_trees(feature, left, right, n_nodes, cfg: Config) -> None:
    """The one structural check of a forest, whatever its form (a forest file's arrays,
    :class:`~tauflow.model.nodemem.QuantForest`'s decoded node words): ``feature``,
    ``left``, ``right`` ``(T, N)`` node arrays (``feature`` < 0 at a leaf, whose children
    are not read), ``n_nodes`` ``(T,)``.  Each tree must be one tree from node 0 over
    exactly its ``n_nodes`` nodes (every child inside, each node reached once), at most
    ``cfg.max_depth`` splits deep, at most ``cfg.max_splits`` splits, every split on a
    feature index below ``cfg.n_inputs``.  Raises :class:`ForestError` (one line) at the
    first violation."""
    feature, left, right = (np.asarray(a) for a in (feature, left, right))
    n_nodes = np.asarray(n_nodes)
    if (feature.ndim != 2 or left.shape != feature.shape or right.shape != feature.shape
            or n_nodes.shape != feature.shape[:1]):
        raise ForestError(f"node arrays of shapes feature {feature.shape}, left {left.shape}, "
                          f"right {right.shape}, n_nodes {n_nodes.shape}: not one (trees, "
                          f"nodes) layout")
    T, N = feature.shape
    if T == 0:
        raise ForestError("the forest has no trees")
    for t in range(T):
        n = int(n_nodes[t])
        if not 1 <= n <= N:
            raise ForestError(f"tree {t}: node count {n}, not within 1..{N}")
        depth = np.full(n, -1, np.int64)
        depth[0], stack, splits = 0, [0], 0
        while stack:
            i = stack.pop()
            f = int(feature[t, i])
            if f < 0:
                continue
            if f >= cfg.n_inputs:
                raise ForestError(f"tree {t} node {i}: feature {f}, the configuration has "
                                  f"{cfg.n_inputs} inputs")
            splits += 1
            if depth[i] + 1 > cfg.max_depth:
                raise ForestError(f"tree {t} is deeper than the bound {cfg.max_depth} "
                                  f"(node {i} splits at depth {int(depth[i])})")
            for c in (int(left[t, i]), int(right[t, i])):
                if not 0 <= c < n:
                    raise ForestError(f"tree {t} node {i}: child {c} outside the tree "
                                      f"(nodes 0..{n - 1})")
                if depth[c] >= 0:
                    raise ForestError(f"tree {t} node {i}: child {c} reached twice "
                                      f"(not a tree)")
                depth[c] = depth[i] + 1
                stack.append(c)
        if splits > cfg.max_splits:
            raise ForestError(f"tree {t} has {splits} splits, more than the bound "
                              f"{cfg.max_splits}")
        lost = np.flatnonzero(depth < 0)
        if lost.size:
            raise ForestError(f"tree {t}: node {int(lost[0])} not reached from the root "
                              f"(node count {n})")


def default_forest_path(cfg: Config | None = None) -> Path:
    from .config import DEFAULT
    cfg = DEFAULT if cfg is None else cfg
    return Path(__file__).resolve().parent / "forests" / f"{cfg.name}.npz"


def load_default(cfg: Config | None = None) -> Forest:
    """The forest shipped for ``cfg`` (default configuration if omitted)."""
    from .config import DEFAULT
    cfg = DEFAULT if cfg is None else cfg
    path = default_forest_path(cfg)
    if not path.exists():
        raise ForestError(f"no shipped forest for configuration {cfg.name!r} "
                          f"({path.name}); run `tauflow train`")
    f = Forest.load(path)
    # The probe grid (stride) samples the flow after the trees: not a training choice.
    if f.config.replace(stride=cfg.stride) != cfg:
        raise ForestError(f"{path.name} was trained for another configuration")
    return f
