"""Training set and forest training (Section 3: 2-D translation of natural images).

Each training sequence is one of ``cfg.train_images`` photographs moving at a velocity
drawn as ``cfg.train_speeds`` says (up to ``train_speed`` pixels/frame).  At
``train_locations`` random interior locations both channels' features are computed
exactly as the evaluation computes them (8-bit frames, optionally through the camera
effects ``cfg.train_noise`` and ``cfg.train_flicker``, DoG, temporal and spatial
filters), only on the patch each location needs; a channel's sample is kept when its
total energy reaches the threshold.  Sequences are drawn until ``train_samples``
samples exist.  Everything is a function of the seed: chunk ``i`` of sequences uses
the ``i``-th child of ``SeedSequence(seed)``, whatever the number of workers.
"""

from __future__ import annotations

import functools

import numpy as np

from . import energy
from .config import Config
from .data import training_images
from .forest import Forest
from .sequences import _coeffs, sample, sensor_noise, to_uint8

__all__ = ["training_set", "train_forest", "small_forest", "patch_features"]

_CHUNK = 50  # sequences per work unit


def _bspline_weights(u: np.ndarray) -> np.ndarray:
    """(len(u), 4) cubic B-spline weights of coefficients i-1 .. i+2 at i + u, 0 <= u < 1."""
    v = 1.0 - u
    return np.stack([v**3 / 6, 2 / 3 - u**2 + u**3 / 2, 2 / 3 - v**2 + v**3 / 2, u**3 / 6],
                    axis=1)


def translated_patches(coeffs: np.ndarray, pad: int, py: int, px: int, vx: float,
                       vy: float, radius: int, n: int) -> np.ndarray:
    """``(n, 2r+1, 2r+1)`` uint8 frames of a translation around pixel (py, px).

    Same samples as :func:`~tauflow.model.sequences.translation` (cubic spline,
    reflected image), computed as a separable 4-tap filter because the fractional shift
    is constant over the patch.  ``coeffs`` is the spline-coefficient image padded by
    ``pad`` on each side with reflection.
    """
    side = 2 * radius + 1
    out = np.empty((n, side, side))
    for j, t in enumerate(np.arange(n) - n // 2):
        sy, sx = py - radius - vy * t + pad, px - radius - vx * t + pad
        iy, ix = int(np.floor(sy)), int(np.floor(sx))
        wy = _bspline_weights(np.array([sy - iy]))[0]
        wx = _bspline_weights(np.array([sx - ix]))[0]
        block = coeffs[iy - 1: iy + side + 2, ix - 1: ix + side + 2]
        rows = sum(wy[k] * block[k: k + side] for k in range(4))
        out[j] = sum(wx[k] * rows[:, k: k + side] for k in range(4))
    return to_uint8(out)


def affine_patches(coeffs: np.ndarray, pad: int, py: int, px: int, v0, a: float, w: float,
                   radius: int, n: int) -> np.ndarray:
    """``(n, 2r+1, 2r+1)`` uint8 frames around (py, px) of the locally affine motion
    ``v(p) = v0 + (a I + w J)(p - p0)``, ``J`` the quarter turn (x, y) -> (-y, x).

    Frame ``t`` samples the image where the particle now at ``q`` was at ``t = 0``:
    ``p0 + e^{-At}(q - p0) + (e^{-At} - I) A^{-1} v0``, with ``e^{At} = e^{at} R(wt)``.
    """
    off = np.arange(2 * radius + 1) - radius
    dy, dx = np.meshgrid(off, off, indexing="ij")
    vx0, vy0 = v0
    out = []
    for t in np.arange(n) - n // 2:
        s, th = np.exp(-a * t), -w * t
        c_, s_ = s * np.cos(th), s * np.sin(th)          # e^{-At} = [[c, -s], [s, c]]
        # (e^{-At} - I) A^{-1} v0 by the series sum_k (-t)^k A^(k-1) / k!  (A may be 0)
        gx, gy, term = 0.0, 0.0, np.array([vx0, vy0], dtype=float)
        for k in range(1, 12):
            term = term * (-t) / k
            gx, gy = gx + term[0], gy + term[1]
            term = np.array([a * term[0] - w * term[1], w * term[0] + a * term[1]])
        x = px + c_ * dx - s_ * dy + gx
        y = py + s_ * dx + c_ * dy + gy
        out.append(sample(coeffs, y + pad, x + pad))
    return to_uint8(np.stack(out))


def _camera(frames: np.ndarray, rng, cfg: Config) -> np.ndarray:
    """``(n, nt, side, side)`` uint8 patch stacks through the training's camera effects
    (``cfg.train_noise``, ``cfg.train_flicker``): each stack its own noise sigma, its own
    frame gains and noise, drawn from ``rng``.  Unchanged (and ``rng`` not drawn from)
    when both are 0."""
    if not (cfg.train_noise or cfg.train_flicker):
        return frames
    if rng is None:
        raise ValueError("the configuration's camera effects (train_noise, train_flicker) "
                         "need a random generator")
    sigmas = rng.uniform(0.0, cfg.train_noise, len(frames))
    seeds = rng.integers(0, 2**63, len(frames))
    return np.stack([sensor_noise(f, float(s), cfg.train_flicker, int(k))
                     for f, s, k in zip(frames, sigmas, seeds)])


def _features_of_patches(frames: np.ndarray, cfg: Config):
    """Both channels' raw energies at the centre of each ``(nt, 2r+1, 2r+1)`` patch stack."""
    r = cfg.dog_size // 2 + cfg.ns // 2
    inner = np.arange(cfg.ns) + cfg.dog_size // 2  # the DoG pixels the spatial filters use
    d = energy.dog(energy.to_float(frames), cfg, inner, inner)
    it = np.moveaxis(np.tensordot(cfg.temporal_taps[:, ::-1], d, axes=(1, 1)), 0, 1)
    fx, fy = [], []
    c = cfg.ns // 2
    for one in it:
        ex, ey = energy.spatial_energy(one, cfg, rows=[c], cols=[c])
        fx.append(ex[:, 0, 0])
        fy.append(ey[:, 0, 0])
    return np.array(fx), np.array(fy)


def patch_features(coeffs: np.ndarray, pad: int, points: np.ndarray, vx: float, vy: float,
                   cfg: Config, rng=None) -> tuple[np.ndarray, np.ndarray]:
    """Features of both channels at ``points`` ((n, 2) as (y, x)) of a translation,
    the frames through :func:`_camera` with ``rng`` (needed when it changes them).

    Returns ``(fx, fy)``, each ``(n, n_features)`` raw energies.
    """
    r = cfg.dog_size // 2 + cfg.ns // 2
    frames = np.stack([translated_patches(coeffs, pad, py, px, vx, vy, r, cfg.nt)
                       for py, px in points])
    return _features_of_patches(_camera(frames, rng, cfg), cfg)


def _speed(rng, cfg: Config) -> tuple[float, float]:
    if cfg.train_speeds == "square":
        vx, vy = rng.uniform(-cfg.train_speed, cfg.train_speed, size=2)
    else:
        s, a = rng.uniform(0, cfg.train_speed), rng.uniform(0, 2 * np.pi)
        vx, vy = s * np.cos(a), s * np.sin(a)
    return float(vx), float(vy)


def _chunk(cfg: Config, images: list[np.ndarray], seed_seq) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed_seq)
    coeffs = {}
    margin = cfg.dog_size // 2 + cfg.ns // 2
    # Reach of the backward map: translation plus the affine terms over half a window.
    reach = (cfg.train_speed + cfg.train_affine_rate * 1.5 * margin) * (cfg.nt // 2) * 1.5
    pad = margin + int(np.ceil(reach)) + 3
    h, w = images[0].shape
    xs, ys = [], []
    for _ in range(_CHUNK):
        k = int(rng.integers(len(images)))
        if k not in coeffs:
            coeffs[k] = np.pad(_coeffs(images[k]), pad, mode="symmetric")
        pts = np.stack([rng.integers(margin, h - margin, cfg.train_locations),
                        rng.integers(margin, w - margin, cfg.train_locations)], axis=1)
        if rng.uniform() >= cfg.train_affine:
            vx, vy = _speed(rng, cfg)
            fx, fy = patch_features(coeffs[k], pad, pts, vx, vy, cfg, rng)
            vxs, vys = np.full(len(pts), vx), np.full(len(pts), vy)
        else:
            r = margin
            v0 = np.array([_speed(rng, cfg) for _ in pts])
            ab = rng.uniform(-cfg.train_affine_rate, cfg.train_affine_rate, (len(pts), 2))
            frames = np.stack([affine_patches(coeffs[k], pad, py, px, v, a, b, r, cfg.nt)
                               for (py, px), v, (a, b) in zip(pts, v0, ab)])
            fx, fy = _features_of_patches(_camera(frames, rng, cfg), cfg)
            vxs, vys = v0[:, 0], v0[:, 1]
        for own, other, v in ((fx, fy, vxs), (fy, fx, vys)):
            keep = own.sum(axis=1) >= cfg.energy_threshold
            xs.append(np.stack([own[keep], other[keep]], axis=1))
            ys.append(v[keep])
    return np.concatenate(xs), np.concatenate(ys)


def training_set(cfg: Config, seed: int = 0, jobs: int = -1, progress: bool = True):
    """``(X, y, names)``: ``cfg.train_samples`` samples, speeds, training image names.

    ``X`` is ``(n, 2, n_features)`` raw energies: the channel whose speed ``y`` is, then
    the orthogonal channel at the same pixel.
    """
    from joblib import Parallel, delayed
    from tqdm import tqdm

    named = training_images(cfg.train_images, cfg.image_size)
    images = [a for _, a in named]
    root = np.random.SeedSequence(seed)
    X, y = [], []
    total = 0
    bar = tqdm(total=cfg.train_samples, desc="training samples", unit="smp",
               disable=not progress)
    with Parallel(n_jobs=jobs, return_as="generator") as par:
        while total < cfg.train_samples:
            seeds = root.spawn(8)  # eight chunks per round, in order
            for xb, yb in par(delayed(_chunk)(cfg, images, s) for s in seeds):
                X.append(xb)
                y.append(yb)
                total += len(yb)
                bar.update(min(len(yb), max(cfg.train_samples - bar.n, 0)))
    bar.close()
    X = np.concatenate(X)[: cfg.train_samples]
    y = np.concatenate(y)[: cfg.train_samples]
    return X, y, [n for n, _ in named]


def fit(X: np.ndarray, y: np.ndarray, cfg: Config, seed: int = 0, jobs: int = -1,
        meta: dict | None = None) -> Forest:
    """Fit the forest of ``cfg.forest_kind`` on raw energies ``X`` (``(n, 2,
    n_features)``): ``n_trees`` trees of at most ``max_splits`` splits and depth
    ``max_depth`` either way.

    "random": scikit-learn's ``RandomForestRegressor`` (bootstrap, ``max_features``).
    "boosted": ``HistGradientBoostingRegressor`` (squared error, ``n_trees`` iterations
    at ``learning_rate``, no early stopping, no held-out part; the features binned in
    255 levels, so every threshold lies between two training values), converted by
    :meth:`Forest.from_boosted` so that the mean of the leaves is the boosted sum.
    Returns ``(forest, scikit-learn model)``.
    """
    import sklearn

    feats, _ = energy.forest_inputs(X[:, 0].T, X[:, 1].T, cfg)
    # The trees compare float32 features (Forest.leaf_index): train on the same values.
    feats = feats.astype(np.float32)
    if cfg.forest_kind == "boosted":
        from sklearn.ensemble import HistGradientBoostingRegressor

        model = HistGradientBoostingRegressor(
            loss="squared_error", learning_rate=cfg.learning_rate, max_iter=cfg.n_trees,
            max_leaf_nodes=cfg.max_splits + 1, max_depth=cfg.max_depth,
            min_samples_leaf=cfg.min_samples_leaf, max_features=cfg.max_features,
            l2_regularization=0.0, early_stopping=False, random_state=seed)
    else:
        from sklearn.ensemble import RandomForestRegressor

        model = RandomForestRegressor(
            n_estimators=cfg.n_trees, max_leaf_nodes=cfg.max_splits + 1,
            max_depth=cfg.max_depth, min_samples_leaf=cfg.min_samples_leaf,
            max_features=cfg.max_features, bootstrap=True, random_state=seed, n_jobs=jobs,
        )
    model.fit(feats, y)
    info = {"seed": seed, "n_samples": int(len(y)), "sklearn": sklearn.__version__,
            "numpy": np.__version__, "forest_kind": cfg.forest_kind}
    info.update(meta or {})
    if cfg.forest_kind == "boosted":
        forest = Forest.from_boosted(model, cfg, info)
    else:
        forest = Forest.from_sklearn(model, cfg, info)
    forest.check()
    return forest, model


def _set_key(cfg: Config, seed: int) -> str:
    """Hash of everything the training set depends on (not the forest's own settings)."""
    import hashlib
    import json

    skip = {"feature", "opponent", "cross_channel", "forest_kind", "learning_rate", "n_trees",
            "max_splits", "max_depth", "min_samples_leaf", "max_features", "name", "fx"}
    d = {k: v for k, v in cfg.describe().items() if k not in skip}
    for k in ("train_noise", "train_flicker"):   # clean frames: the set of before they existed
        if not d.get(k):
            d.pop(k, None)
    d["seed"] = seed
    d["_v"] = 2
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def cached_training_set(cfg: Config, seed: int = 0, jobs: int = -1, progress: bool = True,
                        cache_dir=None):
    """:func:`training_set`, kept under ``build/cache`` for other forest settings."""
    from pathlib import Path

    cache = Path(cache_dir or "build/cache") / f"trainset-{_set_key(cfg, seed)}.npz"
    if cache.exists():
        with np.load(cache) as z:
            return z["X"], z["y"], [str(n) for n in z["names"]]
    X, y, names = training_set(cfg, seed, jobs, progress)
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache, X=X, y=y, names=np.array(names))
    return X, y, names


def train_forest(cfg: Config, seed: int = 0, jobs: int = -1, progress: bool = True):
    X, y, names = cached_training_set(cfg, seed, jobs, progress)
    forest, _ = fit(X, y, cfg, seed, jobs, {"training_images": names})
    return forest


@functools.lru_cache(maxsize=None)
def small_forest() -> Forest:
    """The forest of the small configuration trained at speeds up to 2 pixels/frame
    (``small_config(train_speed=2.0)``, seed 0, one job; its training set cached under
    ``build/cache``), once per process: the forest of the RTL tests and the core's
    formal proofs (``forest.config`` is its configuration)."""
    from .config import small_config
    return train_forest(small_config(train_speed=2.0), seed=0, jobs=1, progress=False)
