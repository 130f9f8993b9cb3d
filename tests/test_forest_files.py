"""Malformed forests (issue 18 item 6): every path that reads a forest (``Forest.load``
for ``.npz`` files, ``nodemem.read_image`` for node memory images, the driver's
``load_forest`` for files, folders and word lists, the ``tauflow`` command) refuses
each malformed case with its own one-line ``ForestError`` (a ``ValueError``), and the
driver refuses it before any register access: a recording back end sees no write (and
no read).  A good forest through the same back end is written word by word (the
recorder records)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from tauflow.driver import DriverError, Tauflow
from tauflow.model import cli
from tauflow.model.forest import Forest, ForestError
from tauflow.model.nodemem import (QuantForest, check_words, memory_depth, read_image,
                                   write_image)
from tauflow.rtl.regmap import core_map

from helpers import small_forest


class Recorder:
    """A synchronous register back end that records every access; FOREST_STATUS reads
    writable, everything else 0."""

    def __init__(self, cfg):
        self.map = core_map(cfg)
        self.reads, self.writes = [], []

    def read(self, offset):
        self.reads.append(offset)
        if offset == self.map["FOREST_STATUS"].offset:
            return self.map["FOREST_STATUS"].encode(writable=1)
        return 0

    def write(self, offset, value):
        self.writes.append((offset, value))


def _arrays(forest):
    return {k: np.array(getattr(forest, k)) for k in
            ("feature", "threshold", "left", "right", "value", "n_nodes")}


def _save(path, forest, *, config=None, drop=(), **arrays):
    """Write a forest file with ``forest``'s arrays, some replaced (``arrays``) or left
    out (``drop``), and its configuration (or ``config``, a dict of changes)."""
    a = _arrays(forest)
    a.update(arrays)
    stored = {k: v for k, v in forest.config.describe().items() if k != "fx"}
    stored.update(config or {})
    z = {"format": "tauflow-forest", "version": 1, "config": json.dumps(stored),
         "meta": json.dumps(forest.meta), **a}
    for k in drop:
        z.pop(k)
    np.savez(path, **z)
    return path


def _split_tree(forest):
    """A tree and one of its split nodes below the root."""
    t = int(np.argmin(forest.n_nodes))
    i = int(np.flatnonzero(forest.feature[t, 1:forest.n_nodes[t]] >= 0)[0]) + 1
    return t, i


# --- forest files (.npz) ----------------------------------------------------------------

def _npz_garbage(tmp, f):
    (tmp / "f.npz").write_bytes(b"not a zip file at all")
    return tmp / "f.npz", "cannot read forest .*f.npz"


def _npz_format(tmp, f):
    np.savez(tmp / "f.npz", format="something-else", version=1)
    return tmp / "f.npz", "f.npz: not a tauflow forest file"


def _npz_version(tmp, f):
    p = _save(tmp / "f.npz", f)
    with np.load(p) as npz:
        z = dict(npz)
    z["version"] = np.array(2)
    np.savez(p, **z)
    return p, "f.npz: forest format version 2, this tauflow reads version 1"


def _npz_missing_array(tmp, f):
    return _save(tmp / "f.npz", f, drop=("right",)), "cannot read forest .*right"


def _npz_shapes(tmp, f):
    return (_save(tmp / "f.npz", f, threshold=np.zeros((2, 3))),
            r"threshold has shape \(2, 3\)")


def _npz_node_count_over(tmp, f):
    nn = np.array(f.n_nodes)
    nn[1] = f.feature.shape[1] + 5
    return (_save(tmp / "f.npz", f, n_nodes=nn),
            f"tree 1: node count {nn[1]}, not within 1..{f.feature.shape[1]}")


def _npz_node_count_unreached(tmp, f):
    """A split turned leaf: the node count includes its subtree, which no path reaches."""
    t, i = _split_tree(f)
    feature = np.array(f.feature)
    feature[t, i] = -1
    return (_save(tmp / "f.npz", f, feature=feature),
            f"tree {t}: node \\d+ not reached from the root \\(node count {f.n_nodes[t]}\\)")


def _npz_child_outside(tmp, f):
    right = np.array(f.right)
    right[0, 0] = f.n_nodes[0] + 3
    return (_save(tmp / "f.npz", f, right=right),
            f"tree 0 node 0: child {f.n_nodes[0] + 3} outside the tree")


def _npz_child_negative(tmp, f):
    left = np.array(f.left)
    left[2, 0] = -1
    return _save(tmp / "f.npz", f, left=left), "tree 2 node 0: child -1 outside the tree"


def _npz_cycle(tmp, f):
    t, i = _split_tree(f)
    right = np.array(f.right)
    right[t, i] = 0
    return _save(tmp / "f.npz", f, right=right), f"tree {t} node {i}: child 0 reached twice"


def _npz_too_deep(tmp, f):
    return (_save(tmp / "f.npz", f, config={"max_depth": 2}),
            "tree 0 is deeper than the bound 2")


def _npz_too_many_splits(tmp, f):
    return (_save(tmp / "f.npz", f, config={"max_splits": 3}),
            "tree 0 has \\d+ splits, more than the bound 3")


def _npz_feature(tmp, f):
    feature = np.array(f.feature)
    feature[1, 0] = f.config.n_inputs
    return (_save(tmp / "f.npz", f, feature=feature),
            f"tree 1 node 0: feature {f.config.n_inputs}, the configuration has")


# --- node memory images (folders) --------------------------------------------------------

def _image(tmp, f):
    return write_image(QuantForest.from_forest(f, f.config), tmp / "img")


def _edit_meta(folder, **changes):
    meta = json.loads((folder / "forest.json").read_text())
    meta.update(changes)
    (folder / "forest.json").write_text(json.dumps(meta))
    return meta


def _edit_tree(folder, k, edit):
    p = folder / f"tree_{k:02d}.hex"
    lines = p.read_text().split()
    edit(lines)
    p.write_text("".join(v + "\n" for v in lines))


def _img_format(tmp, f):
    d = _image(tmp, f)
    _edit_meta(d, format="something-else")
    return d, "img: not a tauflow node memory image \\(format 'something-else'\\)"


def _img_version(tmp, f):
    d = _image(tmp, f)
    _edit_meta(d, version=1)
    return d, "img: node memory image version 1, this tauflow reads version 2"


def _img_word_bits(tmp, f):
    d = _image(tmp, f)
    _edit_meta(d, word_bits=30)
    return d, "img: 30-bit node words, the configuration's are 31 bits"


def _img_no_json(tmp, f):
    d = _image(tmp, f)
    (d / "forest.json").unlink()
    return d, "img: cannot read forest.json"


def _img_node_count(tmp, f):
    d = _image(tmp, f)
    meta = json.loads((d / "forest.json").read_text())
    n = meta["n_nodes"]
    _edit_meta(d, n_nodes=[n[0] + 1] + n[1:])
    return d, f"img: tree_00.hex holds {n[0]} words, forest.json says {n[0] + 1}"


def _img_missing_tree(tmp, f):
    d = _image(tmp, f)
    (d / "tree_01.hex").unlink()
    return d, "img: cannot read tree_01.hex"


def _img_not_hex(tmp, f):
    d = _image(tmp, f)
    _edit_tree(d, 2, lambda lines: lines.__setitem__(3, "zz"))
    return d, "img: tree_02.hex line 4: 'zz' is not a hex word"


def _img_wide_word(tmp, f):
    d = _image(tmp, f)
    _edit_tree(d, 1, lambda lines: lines.__setitem__(0, "80000000"))
    return d, "img: tree 1 node 0: word 0x80000000 is not 31 bits"


def _img_child_outside(tmp, f):
    d = _image(tmp, f)
    qf = QuantForest.from_forest(f, f.config)
    a = f.config.fx.node_addr_bits
    w0 = qf.words()[0][0]
    n = int(qf.n_nodes[0])
    _edit_tree(d, 0, lambda lines: lines.__setitem__(0, f"{(w0 >> a) << a | n:08x}"))
    return d, f"img: tree 0 node 0: child {n} outside the tree"


# --- node word lists (the driver's own form) -----------------------------------------

def _words(f):
    return QuantForest.from_forest(f, f.config).words()


def _set_word(f, t, i, word):
    words = _words(f)
    words[t][i] = word
    return words


def _split_word(cfg, feature, right):
    fx = cfg.fx
    return feature << (fx.feature.width + fx.node_addr_bits) | right


def _leaf_word(cfg, value=0, child=0):
    fx = cfg.fx
    leaf = (1 << fx.node_feature_bits) - 1
    return ((leaf << fx.feature.width | value & ((1 << fx.feature.width) - 1))
            << fx.node_addr_bits | child)


def _words_too_deep(tmp, f):
    cfg = f.config
    d = cfg.max_depth + 1
    chain = []
    for k in range(d):                 # node 2k splits: left 2k + 1 a leaf, right 2k + 2
        chain += [_split_word(cfg, 0, 2 * k + 2), _leaf_word(cfg)]
    words = _words(f)
    words[3] = chain + [_leaf_word(cfg)]
    return words, f"tree 3 is deeper than the bound {cfg.max_depth}"


def _words_leaf_child(tmp, f):
    words, fx = _words(f), f.config.fx
    shift = fx.feature.width + fx.node_addr_bits
    i = next(k for k, w in enumerate(words[1]) if w >> shift == (1 << fx.node_feature_bits) - 1)
    words[1][i] |= 1
    return words, f"tree 1 node {i}: a leaf with child field 1, not 0"


def _words_leaf_value(tmp, f):
    cfg = f.config
    return (_set_word(f, 0, 0, _leaf_word(cfg, value=cfg.fx.leaf.max + 1)),
            f"tree 0 node 0: leaf value {cfg.fx.leaf.max + 1} beyond")


def _words_right_before(tmp, f):
    t, i = _split_tree(f)
    words = _words(f)
    qf = QuantForest.from_forest(f, f.config)
    k = next(j for j in range(1, int(qf.n_nodes[t])) if qf.feature[t, j] >= 0)
    a = f.config.fx.node_addr_bits
    words[t][k] = (words[t][k] >> a) << a | k
    return words, f"tree {t} node {k}: right child {k} not after its parent"


def _words_empty_tree(tmp, f):
    words = _words(f)
    words[2] = []
    return words, f"tree 2 has 0 nodes, the node memory 1..{memory_depth(f.config)}"


def _words_too_many(tmp, f):
    words = _words(f)
    n = memory_depth(f.config) + 1
    words[2] = [_leaf_word(f.config)] * n
    return words, f"tree 2 has {n} nodes, the node memory 1..{n - 1}"


def _words_feature(tmp, f):
    cfg = f.config
    words = _set_word(f, 0, 0, _split_word(cfg, cfg.n_inputs, 2))
    words[0][1:3] = [_leaf_word(cfg), _leaf_word(cfg)]
    words[0] = words[0][:3]
    return words, f"tree 0 node 0: feature {cfg.n_inputs}, the configuration has"


def _words_not_int(tmp, f):
    return _set_word(f, 0, 0, 1.5), "tree 0 node 0: 1.5 is not an integer word"


CASES = {k[1:]: v for k, v in globals().items()
         if k.startswith(("_npz_", "_img_", "_words_")) and callable(v)}


@pytest.mark.parametrize("case", sorted(CASES))
def test_malformed_forest_loader(case, tmp_path):
    """The loader of the form refuses the case with its one-line message."""
    cfg, forest = small_forest()
    given, msg = CASES[case](tmp_path, forest)
    with pytest.raises(ForestError, match=msg) as e:
        if case.startswith("npz"):
            Forest.load(given)
        elif case.startswith("img"):
            read_image(given, cfg)
        else:
            check_words(given, cfg)
    assert isinstance(e.value, ValueError) and "\n" not in str(e.value)


@pytest.mark.parametrize("case", sorted(CASES))
def test_malformed_forest_driver_writes_nothing(case, tmp_path):
    """The driver refuses the case with the loader's message before any register access."""
    cfg, forest = small_forest()
    given, msg = CASES[case](tmp_path, forest)
    bus = Recorder(cfg)
    with pytest.raises(ForestError, match=msg):
        Tauflow(bus, cfg).load_forest(given)
    assert bus.writes == [] and bus.reads == []


@pytest.mark.parametrize("case", sorted(c for c in CASES if c.startswith("npz")))
def test_malformed_forest_cli(case, tmp_path, capsys):
    """``tauflow fixed image --forest BAD``: exit status 2, one line on stderr, nothing
    written."""
    _, forest = small_forest()
    given, msg = CASES[case](tmp_path, forest)
    out = tmp_path / "image"
    assert cli.main(["fixed", "image", "--forest", str(given), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("tauflow: error: ")
    assert re.search(msg, err), err
    assert not out.exists()


@pytest.mark.parametrize("form", ["npz", "image", "words"])
def test_good_forest_driver_writes_every_word(form, tmp_path):
    """The recorder's control: a good forest in each form is written, three register
    writes per node word (address, low, high) after the dropped-flag clear, then the
    commit."""
    cfg, forest = small_forest()
    words = _words(forest)
    given = {"npz": lambda: forest.save(tmp_path / "f.npz") or tmp_path / "f.npz",
             "image": lambda: _image(tmp_path, forest), "words": lambda: words}[form]()
    bus = Recorder(cfg)
    assert Tauflow(bus, cfg).load_forest(given) == sum(map(len, words))
    rmap = bus.map
    hi = [v for o, v in bus.writes if o == rmap["FOREST_DATA_HI"].offset]
    assert len(bus.writes) == 1 + 3 * sum(map(len, words)) + 1
    assert hi == [w >> rmap["FOREST_DATA_LO"]["bits"].width for t in words for w in t]
    assert bus.writes[-1][0] == rmap["FOREST_CTRL"].offset


def test_tree_count_is_the_drivers_check(tmp_path):
    """A well-formed forest of another tree count: DriverError, nothing written."""
    cfg, forest = small_forest()
    bus = Recorder(cfg)
    with pytest.raises(DriverError, match=f"has 3 trees, the core {cfg.n_trees}"):
        Tauflow(bus, cfg).load_forest(_words(forest)[:3])
    assert bus.writes == []
