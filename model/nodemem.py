"""The quantised forest: the node memories the RTL's tree engines load.

Node word (``node_word_bits`` = 8 + 13 + 10 = 31 bits for the default formats),
most significant field first::

    [ feature : node_feature_bits ][ threshold : feature.width ][ right : addr ]

Node 0 of each tree is the root and the nodes are in preorder, left subtree first, so a
split node's left child is the next word (``i + 1``) and only the right child's address
is stored.  A split node goes left when ``x[feature] <= threshold`` (signed compare of
the feature word), else to ``right``.  A leaf has ``feature`` all ones (``LEAF``); its
value (``leaf`` format, ``leaf.width`` bits, two's complement) sits in the low bits of the
threshold field, sign-extended; its child field is zero.  Every child address is larger
than its parent's.

Files (:func:`write_image`): ``tree_NN.hex``, one word per line as fixed-width hex (the
``$readmemh`` format, one memory per tree engine), ``forest.json`` listing the trees,
field widths and the node count of each.

Thresholds are quantised in the feature word's own format: with the feature code
``c = x * scale``, ``x <= t`` becomes ``c <= floor(t * scale)``, so the fixed model and the
RTL make the same comparison on the same integer.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import Config
from .fixedpoint import quantize, saturate
from .forest import ForestError, check_trees

__all__ = ["QuantForest", "feature_scale", "preorder", "write_image", "read_image", "node_word_bits",
           "memory_depth", "check_words", "IMAGE_FORMAT", "IMAGE_VERSION"]

#: ``forest.json``'s ``format`` and ``version``.
IMAGE_FORMAT = "tauflow-node-memory"
IMAGE_VERSION = 2


def memory_depth(cfg: Config) -> int:
    """Words of each node memory: the next power of two holding the largest tree a
    forest of ``cfg`` can have (``2 * max_splits + 1`` nodes), at most the
    ``2**node_addr_bits`` the child fields reach.  Any forest trained for ``cfg``
    (``Forest.check``) then fits, so a new forest loads through the RTL's write port
    without a new bitstream (1024 words for the default 500 splits)."""
    need = 2 * cfg.max_splits + 1
    return min(1 << (need - 1).bit_length(), 1 << cfg.fx.node_addr_bits)


def preorder(forest):
    """The trees' nodes renumbered in preorder, left subtree first (the node memory's
    order, whatever order the trainer numbered them in): ``feature``, ``left``,
    ``right`` in the new numbering and ``old``, the old index of every new node (all
    ``(T, N)``; past a tree's nodes: leaves, ``old`` 0)."""
    T, N = forest.feature.shape
    feature = np.full((T, N), -1, np.int64)
    left, right, old = (np.zeros((T, N), np.int64) for _ in range(3))
    for t in range(T):
        order, stack = [], [0]
        while stack:
            i = stack.pop()
            order.append(i)
            if forest.feature[t, i] >= 0:
                stack += [int(forest.right[t, i]), int(forest.left[t, i])]
        if len(order) != int(forest.n_nodes[t]) or len(set(order)) != len(order):
            raise ValueError(f"tree {t}: its nodes are not one tree from node 0")
        new = {o: k for k, o in enumerate(order)}
        for k, i in enumerate(order):
            old[t, k] = i
            if forest.feature[t, i] >= 0:
                feature[t, k] = forest.feature[t, i]
                left[t, k] = new[int(forest.left[t, i])]
                right[t, k] = new[int(forest.right[t, i])]
    return feature, left, right, old


def node_word_bits(cfg: Config) -> int:
    fx = cfg.fx
    return fx.node_feature_bits + fx.feature.width + fx.node_addr_bits


def feature_scale(cfg: Config) -> np.ndarray:
    """Codes per float-model feature unit, for each forest input."""
    fx = cfg.fx
    log = 2.0**fx.log_frac
    per = np.full(cfg.n_features, log)
    if cfg.feature == "raw":
        from .energy import RAW_SCALE
        e = 255.0**2 * 2.0 ** (2 * fx.spatial.frac)  # energy codes per float energy unit
        per[:] = e / RAW_SCALE / 2.0**fx.raw_shift
    own = np.concatenate([per, np.full(cfg.n_inputs // (2 if cfg.cross_channel else 1)
                                       - cfg.n_features, log)])
    return np.concatenate([own, own]) if cfg.cross_channel else own


@dataclass
class QuantForest:
    """Integer trees: ``feature`` (-1 at a leaf), ``threshold`` and ``leaf`` codes,
    ``left``/``right`` node addresses, ``n_nodes`` per tree."""

    feature: np.ndarray
    threshold: np.ndarray
    left: np.ndarray
    right: np.ndarray
    leaf: np.ndarray
    n_nodes: np.ndarray
    config: Config

    @property
    def n_trees(self) -> int:
        return self.feature.shape[0]

    @property
    def LEAF(self) -> int:
        return (1 << self.config.fx.node_feature_bits) - 1

    @classmethod
    def from_forest(cls, forest, cfg: Config | None = None) -> "QuantForest":
        cfg = forest.config if cfg is None else cfg
        fx = cfg.fx
        if int(np.max(forest.n_nodes)) > memory_depth(cfg):
            raise ValueError("a tree has more nodes than the node memory holds")
        if cfg.n_inputs >= (1 << fx.node_feature_bits) - 1:
            raise ValueError("feature index field too narrow for the forest inputs")
        feature, left, right, old = preorder(forest)
        split = feature >= 0
        f = np.where(split, feature, 0).astype(np.int64)
        scale = feature_scale(cfg)[f]
        t = np.arange(feature.shape[0])[:, None]
        thr = np.floor(forest.threshold[t, old] * scale)
        thr = np.where(split, saturate(np.clip(thr, -2.0**62, 2.0**62).astype(np.int64),
                                       fx.feature), 0)
        leaf = np.where(split, 0, quantize(forest.value[t, old], fx.leaf))
        return cls(np.where(split, feature, -1).astype(np.int64), thr,
                   np.where(split, left, 0), np.where(split, right, 0),
                   leaf, np.asarray(forest.n_nodes, dtype=np.int64), cfg)

    def traverse(self, x: np.ndarray):
        """Leaf codes ``(T, n)`` and split nodes visited ``(T, n)`` for feature codes
        ``x`` ``(n, n_inputs)`` (int64)."""
        x = np.asarray(x, dtype=np.int64)
        n = x.shape[0]
        t = np.arange(self.n_trees)[:, None]
        rows = np.arange(n)[None, :]
        node = np.zeros((self.n_trees, n), dtype=np.int64)
        depth = np.zeros((self.n_trees, n), dtype=np.int64)
        for _ in range(self.config.max_depth + 1):
            f = self.feature[t, node]
            split = f >= 0
            if not split.any():
                break
            go_left = x[rows, np.maximum(f, 0)] <= self.threshold[t, node]
            child = np.where(go_left, self.left[t, node], self.right[t, node])
            node = np.where(split, child, node)
            depth += split
        return self.leaf[t, node], depth

    def compiled(self):
        """The trees for the compiled walk
        (:class:`~tauflow.model.forest.CompiledTrees`; built once)."""
        from .forest import CompiledTrees
        return CompiledTrees.of(self)

    def leaves_fast(self, x: np.ndarray) -> np.ndarray:
        """:meth:`traverse`'s leaf codes ``(T, n)`` by the compiled walk: the same
        integer comparisons (feature codes and thresholds are 24-bit words, exact in
        float32 and float64)."""
        lim = 1 << 24
        if x.size and (int(x.max()) > lim or int(x.min()) < -lim
                       or np.abs(self.threshold).max() > lim):
            raise OverflowError("feature words beyond 24 bits are not exact in float32")
        node = self.compiled().apply(x)
        return self.leaf[np.arange(self.n_trees)[:, None], node]

    # --- memory image ----------------------------------------------------------------
    def words(self) -> list[list[int]]:
        """Node words of each tree (Python ints, ``node_word_bits`` wide)."""
        fx = self.config.fx
        a, w = fx.node_addr_bits, fx.feature.width
        mask_w = (1 << w) - 1
        out = []
        for k in range(self.n_trees):
            tree = []
            for i in range(int(self.n_nodes[k])):
                if self.feature[k, i] < 0:
                    word = (self.LEAF << (w + a)) | ((int(self.leaf[k, i]) & mask_w) << a)
                else:
                    if int(self.left[k, i]) != i + 1:
                        raise ValueError(f"tree {k} node {i}: left child "
                                         f"{int(self.left[k, i])}, not the next node")
                    word = ((int(self.feature[k, i]) << (w + a))
                            | ((int(self.threshold[k, i]) & mask_w) << a)
                            | int(self.right[k, i]))
                tree.append(word)
            out.append(tree)
        return out

    @classmethod
    def from_words(cls, words: list[list[int]], cfg: Config) -> "QuantForest":
        fx = cfg.fx
        a, w = fx.node_addr_bits, fx.feature.width
        leaf_id = (1 << fx.node_feature_bits) - 1
        size = max(len(t) for t in words)
        T = len(words)
        feature = np.full((T, size), -1, np.int64)
        thr, left, right, leaf = (np.zeros((T, size), np.int64) for _ in range(4))

        def signed(v, bits):
            return v - (1 << bits) if v >> (bits - 1) else v

        for k, tree in enumerate(words):
            for i, word in enumerate(tree):
                fi = word >> (w + a)
                field = signed((word >> a) & ((1 << w) - 1), w)
                if fi == leaf_id:
                    leaf[k, i] = field
                else:
                    feature[k, i] = fi
                    thr[k, i] = field
                    left[k, i] = i + 1
                    right[k, i] = word & ((1 << a) - 1)
        nn = np.array([len(t) for t in words], np.int64)
        return cls(feature, thr, left, right, leaf, nn, cfg)


def write_image(qf: QuantForest, folder) -> Path:
    """Write ``tree_NN.hex`` and ``forest.json`` into ``folder``; returns the folder."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    bits = node_word_bits(qf.config)
    digits = (bits + 3) // 4
    words = qf.words()
    for k, tree in enumerate(words):
        (folder / f"tree_{k:02d}.hex").write_text("".join(f"{v:0{digits}x}\n" for v in tree))
    fx = qf.config.fx
    meta = {"format": IMAGE_FORMAT, "version": IMAGE_VERSION, "trees": len(words),
            "word_bits": bits, "depth": memory_depth(qf.config),
            "fields_msb_first": {"feature": fx.node_feature_bits,
                                 "threshold": fx.feature.width,
                                 "right": fx.node_addr_bits},
            "left_child": "the next word (preorder)",
            "leaf_feature": qf.LEAF, "leaf_value_bits": fx.leaf.width,
            "threshold_format": str(fx.feature), "leaf_format": str(fx.leaf),
            "n_nodes": [len(t) for t in words],
            "bytes": sum(len(t) for t in words) * bits / 8}
    (folder / "forest.json").write_text(json.dumps(meta, indent=1) + "\n")
    return folder


def check_words(words, cfg: Config) -> QuantForest:
    """Check node words per tree (lists of ints) for the node memories of ``cfg`` and
    return them decoded: each tree 1 .. :func:`memory_depth` words, each word
    :func:`node_word_bits` wide, a leaf's child field zero and its value within the leaf
    format, a split's right child after it; then the tree structure and bounds
    (:func:`~tauflow.model.forest.check_trees`).  Raises
    :class:`~tauflow.model.forest.ForestError` (one line) at the first fault: the one
    check every path that reads or writes node words makes (:func:`read_image`, the
    driver's forest load)."""
    fx = cfg.fx
    a, w = fx.node_addr_bits, fx.feature.width
    bits, depth = node_word_bits(cfg), memory_depth(cfg)
    leaf_id = (1 << fx.node_feature_bits) - 1
    if not len(words):
        raise ForestError("the forest has no trees")
    for t, tree in enumerate(words):
        if not 1 <= len(tree) <= depth:
            raise ForestError(f"tree {t} has {len(tree)} nodes, the node memory 1..{depth}")
        for i, word in enumerate(tree):
            if not isinstance(word, (int, np.integer)) or isinstance(word, bool):
                raise ForestError(f"tree {t} node {i}: {word!r} is not an integer word")
            word = int(word)
            if not 0 <= word < 1 << bits:
                raise ForestError(f"tree {t} node {i}: word {word:#x} is not {bits} bits")
            field = (word >> a) & ((1 << w) - 1)
            field -= (field >> (w - 1)) << w
            if word >> (w + a) == leaf_id:
                if word & ((1 << a) - 1):
                    raise ForestError(f"tree {t} node {i}: a leaf with child field "
                                      f"{word & ((1 << a) - 1)}, not 0")
                if not fx.leaf.min <= field <= fx.leaf.max:
                    raise ForestError(f"tree {t} node {i}: leaf value {field} beyond "
                                      f"{fx.leaf} ({fx.leaf.min}..{fx.leaf.max})")
            elif (word & ((1 << a) - 1)) <= i:
                raise ForestError(f"tree {t} node {i}: right child {word & ((1 << a) - 1)} "
                                  f"not after its parent (nodes are in preorder)")
    qf = QuantForest.from_words([[int(v) for v in tree] for tree in words], cfg)
    check_trees(qf.feature, qf.left, qf.right, qf.n_nodes, cfg)
    return qf


def read_image(folder, cfg: Config) -> QuantForest:
    """The node memory image in ``folder`` (:func:`write_image`), checked
    (:func:`check_words`, and ``forest.json`` against the files): any fault is a
    :class:`~tauflow.model.forest.ForestError` naming the folder, one line."""
    folder = Path(folder)
    try:
        return _read_image(folder, cfg)
    except ForestError as e:
        raise ForestError(f"{folder}: {e}") from None


def _read_image(folder: Path, cfg: Config) -> QuantForest:
    try:
        meta = json.loads((folder / "forest.json").read_text())
    except OSError as e:
        raise ForestError(f"cannot read forest.json ({e.strerror})") from None
    except ValueError as e:
        raise ForestError(f"forest.json is not JSON ({e})") from None
    if not isinstance(meta, dict) or meta.get("format") != IMAGE_FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else None
        raise ForestError(f"not a tauflow node memory image (format {got!r})")
    if meta.get("version") != IMAGE_VERSION:
        raise ForestError(f"node memory image version {meta.get('version')!r}, this "
                          f"tauflow reads version {IMAGE_VERSION}")
    if meta.get("word_bits") != node_word_bits(cfg):
        raise ForestError(f"{meta.get('word_bits')!r}-bit node words, the configuration's "
                          f"are {node_word_bits(cfg)} bits")
    trees, counts = meta.get("trees"), meta.get("n_nodes")
    if not isinstance(trees, int) or trees < 1:
        raise ForestError(f"forest.json: trees {trees!r}, not a positive count")
    if not (isinstance(counts, list) and len(counts) == trees):
        raise ForestError(f"forest.json: n_nodes {counts!r}, not one count per tree "
                          f"({trees})")
    words = []
    for k in range(trees):
        name = f"tree_{k:02d}.hex"
        try:
            lines = (folder / name).read_text().split()
        except OSError as e:
            raise ForestError(f"cannot read {name} ({e.strerror})") from None
        if len(lines) != counts[k]:
            raise ForestError(f"{name} holds {len(lines)} words, forest.json says "
                              f"{counts[k]!r}")
        try:
            words.append([int(v, 16) for v in lines])
        except ValueError:
            bad = next(j for j, v in enumerate(lines) if not _is_hex(v))
            raise ForestError(f"{name} line {bad + 1}: {lines[bad]!r} is not a hex "
                              f"word") from None
    return check_words(words, cfg)


def _is_hex(v: str) -> bool:
    try:
        int(v, 16)
    except ValueError:
        return False
    return True
