"""Images: the shared evaluation data, the real looming sequence, training photographs.

Evaluation data are read from ``../shared/data`` beside the project root (override with
``TAUFLOW_DATA``) and never copied.  Training photographs come only from installed
packages (scikit-image, scikit-learn, matplotlib) and never include an evaluation image.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
from PIL import Image

from .config import DEFAULT

__all__ = [
    "EVAL_IMAGES", "TTC_IMAGES", "data_dir", "load_gray", "eval_image", "eval_source",
    "nasa_frames", "training_images", "validation_images",
]

EVAL_IMAGES = ("Army", "Backyard", "Basketball", "Dumptruck", "Evergreen", "Grove",
               "Mequon", "Schefflera", "Teddy", "Urban", "Wooden", "Yosemite")
TTC_IMAGES = ("Army", "Dumptruck", "Yosemite")


class DataError(RuntimeError):
    """Input data missing or unreadable (reported as a one-line error by the CLI)."""


def data_dir() -> Path:
    env = os.environ.get("TAUFLOW_DATA")
    d = Path(env) if env else Path(__file__).resolve().parent.parent.parent / "shared" / "data"
    if not d.is_dir():
        raise DataError(f"shared data folder not found: {d} (set TAUFLOW_DATA)")
    return d


def load_gray(path, size: tuple[int, int] | None = None) -> np.ndarray:
    """Image file as float64 gray (0..255), optionally resized to ``size`` = (h, w)."""
    try:
        with Image.open(path) as im:
            im = im.convert("L")
            if size is not None and im.size != (size[1], size[0]):
                im = im.resize((size[1], size[0]), Image.Resampling.LANCZOS)
            return np.asarray(im, dtype=np.float64)
    except (OSError, ValueError) as e:
        raise DataError(f"cannot read image {path}: {e}") from None


def eval_source(name: str) -> np.ndarray:
    """Full-resolution gray Middlebury ``frame10.png`` of one sequence."""
    return load_gray(data_dir() / "middlebury-eval" / name / "frame10.png")


def eval_image(name: str, size=DEFAULT.image_size) -> np.ndarray:
    """Gray Middlebury image at the paper's 320x240 (Section 3.1)."""
    return load_gray(data_dir() / "middlebury-eval" / name / "frame10.png", size)


def nasa_frames() -> np.ndarray:
    """The 37 real frames of Barron's NASA Coke-can sequence, in numeric order (uint8)."""
    d = data_dir() / "looming" / "nasa-coke-can"
    files = [p for p in d.iterdir() if re.fullmatch(r"nasa\.-?\d+", p.name)]
    files.sort(key=lambda p: int(p.name.split(".", 1)[1]))
    if not files:
        raise DataError(f"no nasa.* frames in {d}")
    return np.stack([load_gray(p) for p in files]).astype(np.uint8)


def _photographs() -> list[tuple[str, np.ndarray]]:
    """Natural photographs shipped inside installed packages, as gray float arrays."""
    import matplotlib.cbook
    import skimage.data as sd
    from sklearn.datasets import load_sample_images

    def gray(a):
        a = np.asarray(a)
        if a.ndim == 3:
            a = a[..., :3] @ np.array([0.299, 0.587, 0.114])
        a = a.astype(np.float64)
        return a * (255.0 / a.max()) if a.max() <= 1.0 else a

    out = []
    for name in ("astronaut", "camera", "coffee", "chelsea", "rocket", "brick", "grass",
                 "gravel", "coins", "moon", "clock", "hubble_deep_field",
                 "immunohistochemistry", "retina"):
        out.append((name, gray(getattr(sd, name)())))
    out.append(("motorcycle", gray(sd.stereo_motorcycle()[0])))
    sk = load_sample_images()
    for name, img in zip(("china", "flower"), sk.images):
        out.append((name, gray(img)))
    with matplotlib.cbook.get_sample_data("grace_hopper.jpg") as f:
        out.append(("grace_hopper", gray(Image.open(f))))
    return out


def training_images(count: int = DEFAULT.train_images,
                    size=DEFAULT.image_size) -> list[tuple[str, np.ndarray]]:
    """``count`` gray ``size`` training images: crops of packaged photographs.

    Each photograph gives a whole-image resize, then crops of its quadrants at 3/4 of
    its size, taken in turn across photographs until ``count`` images exist.
    """
    return _views(count, size)


def validation_images(count: int = 12, size=DEFAULT.image_size) -> list[tuple[str, np.ndarray]]:
    """``count`` views that follow the training views in :func:`training_images`' order.

    For choosing between designs without looking at the evaluation images (they overlap
    the training photographs in content, so they judge designs, not final accuracy).
    """
    return _views(DEFAULT.train_images + count, size)[DEFAULT.train_images:]


def _views(count: int, size) -> list[tuple[str, np.ndarray]]:
    h, w = size
    photos = _photographs()
    views = []
    for name, a in photos:
        views.append([(f"{name}", a)])
        H, W = a.shape
        ch, cw = int(H * 0.75), int(W * 0.75)
        for i, (y0, x0) in enumerate(((0, 0), (H - ch, W - cw), (0, W - cw), (H - ch, 0))):
            views[-1].append((f"{name}/crop{i}", a[y0:y0 + ch, x0:x0 + cw]))
    out = []
    level = 0
    while len(out) < count:
        for v in views:
            if level < len(v) and len(out) < count:
                name, a = v[level]
                im = Image.fromarray(a.astype(np.float32)).resize(
                    (w, h), Image.Resampling.LANCZOS)
                out.append((name, np.clip(np.asarray(im, dtype=np.float64), 0, 255)))
        level += 1
        if level > 5:
            raise DataError(f"only {len(out)} training images available, {count} asked")
    return out
