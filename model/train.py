"""Training set and forest training (Section 3: 2-D translation of natural images).

Each training sequence is one of ``cfg.train_images`` photographs moving at a speed
drawn uniformly in ``[-train_speed, train_speed]^2`` pixels/frame.  At
``train_locations`` random interior locations both channels' features are computed
exactly as the evaluation computes them (8-bit frames, DoG, temporal and spatial
filters), only on the patch each location needs; a channel's sample is kept when its
total energy reaches the threshold.  Sequences are drawn until ``train_samples``
samples exist.  Everything is a function of the seed: chunk ``i`` of sequences uses
the ``i``-th child of ``SeedSequence(seed)``, whatever the number of workers.
"""

from __future__ import annotations

import numpy as np

from . import energy
from .config import Config
from .data import training_images
from .forest import Forest
from .sequences import _coeffs, sample, to_uint8

__all__ = ["training_set", "train_forest", "patch_features"]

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


def patch_features(coeffs: np.ndarray, pad: int, points: np.ndarray, vx: float, vy: float,
                   cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """Features of both channels at ``points`` ((n, 2) as (y, x)) of a translation.

    Returns ``(fx, fy)``, each ``(n, n_features)`` raw energies.
    """
    r = cfg.dog_size // 2 + cfg.ns // 2
    frames = np.stack([translated_patches(coeffs, pad, py, px, vx, vy, r, cfg.nt)
                       for py, px in points])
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


def _chunk(cfg: Config, images: list[np.ndarray], seed_seq) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed_seq)
    coeffs = {}
    margin = cfg.dog_size // 2 + cfg.ns // 2
    pad = margin + int(np.ceil(cfg.train_speed * (cfg.nt // 2))) + 3
    h, w = images[0].shape
    xs, ys = [], []
    for _ in range(_CHUNK):
        k = int(rng.integers(len(images)))
        if k not in coeffs:
            coeffs[k] = np.pad(_coeffs(images[k]), pad, mode="symmetric")
        vx, vy = rng.uniform(-cfg.train_speed, cfg.train_speed, size=2)
        pts = np.stack([rng.integers(margin, h - margin, cfg.train_locations),
                        rng.integers(margin, w - margin, cfg.train_locations)], axis=1)
        fx, fy = patch_features(coeffs[k], pad, pts, vx, vy, cfg)
        for f, v in ((fx, vx), (fy, vy)):
            keep = f.sum(axis=1) >= cfg.energy_threshold
            xs.append(f[keep])
            ys.append(np.full(keep.sum(), v))
    return np.concatenate(xs), np.concatenate(ys)


def training_set(cfg: Config, seed: int = 0, jobs: int = -1, progress: bool = True):
    """``(X, y, names)``: ``cfg.train_samples`` raw-energy samples, speeds, image names."""
    from joblib import Parallel, delayed
    from tqdm import tqdm

    named = training_images(cfg.train_images, cfg.image_size)
    images = [a for _, a in named]
    root = np.random.SeedSequence(seed)
    X, y = [], []
    total = 0
    bar = tqdm(total=cfg.train_samples, desc="training samples", unit="smp",
               disable=not progress)
    batch = 0
    with Parallel(n_jobs=jobs, return_as="generator") as par:
        while total < cfg.train_samples:
            seeds = root.spawn(8)  # eight chunks per round, in order
            for xb, yb in par(delayed(_chunk)(cfg, images, s) for s in seeds):
                X.append(xb)
                y.append(yb)
                total += len(yb)
                bar.update(min(len(yb), max(cfg.train_samples - bar.n, 0)))
            batch += 1
    bar.close()
    X = np.concatenate(X)[: cfg.train_samples]
    y = np.concatenate(y)[: cfg.train_samples]
    return X, y, [n for n, _ in named]


def fit(X: np.ndarray, y: np.ndarray, cfg: Config, seed: int = 0, jobs: int = -1,
        meta: dict | None = None) -> Forest:
    """Fit the paper's forest on raw energies ``X`` (transformed per ``cfg.feature``)."""
    import sklearn
    from sklearn.ensemble import RandomForestRegressor

    feats, _ = energy.channel_features(X.T, cfg)
    model = RandomForestRegressor(
        n_estimators=cfg.n_trees, max_leaf_nodes=cfg.max_splits + 1,
        max_depth=cfg.max_depth, min_samples_leaf=cfg.min_samples_leaf,
        max_features=cfg.max_features, bootstrap=True, random_state=seed, n_jobs=jobs,
    )
    model.fit(feats, y)
    info = {"seed": seed, "n_samples": int(len(y)), "sklearn": sklearn.__version__,
            "numpy": np.__version__}
    info.update(meta or {})
    forest = Forest.from_sklearn(model, cfg, info)
    forest.check()
    return forest, model


def train_forest(cfg: Config, seed: int = 0, jobs: int = -1, progress: bool = True):
    X, y, names = training_set(cfg, seed, jobs, progress)
    forest, _ = fit(X, y, cfg, seed, jobs, {"training_images": names})
    return forest
