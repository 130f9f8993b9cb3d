"""Users' frame sequences in (images, folders, videos) and TTC overlays out."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from PIL import Image

from .data import DataError, load_gray

__all__ = ["read_frames", "write_overlay", "heat_rgb", "IMAGE_SUFFIXES", "VIDEO_SUFFIXES"]

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".ras"}
VIDEO_SUFFIXES = {".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg"}


def _natural_key(p: Path):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]


def _read_image(p: Path) -> np.ndarray:
    return load_gray(p).astype(np.uint8)


def _read_video(p: Path) -> list[np.ndarray]:
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(p), pix_fmt="gray", bpp=1)
    try:
        meta = next(gen)
        w, h = meta["size"]
        return [np.frombuffer(b, np.uint8).reshape(h, w).copy() for b in gen]
    except (OSError, RuntimeError, StopIteration, KeyError) as e:
        first = (str(e).strip().splitlines() or [""])[0]
        raise DataError(f"cannot read video {p}: {type(e).__name__}: {first}") from None
    finally:
        gen.close()


def read_frames(inputs: list[str], min_frames: int = 1) -> np.ndarray:
    """Gray uint8 frames ``(n, H, W)`` from image files, one folder, or one video."""
    if not inputs:
        raise DataError("no input frames given")
    paths = [Path(s) for s in inputs]
    for p in paths:
        if not p.exists():
            raise DataError(f"no such file or folder: {p}")
    if len(paths) == 1 and paths[0].is_dir():
        files = sorted((q for q in paths[0].iterdir()
                        if q.is_file() and not q.name.startswith(".")), key=_natural_key)
        if not files:
            raise DataError(f"folder {paths[0]} is empty")
        paths = files
    if len(paths) == 1 and paths[0].suffix.lower() in VIDEO_SUFFIXES:
        frames = _read_video(paths[0])
    else:
        bad = [p for p in paths if p.is_dir()]
        if bad:
            raise DataError(f"{bad[0]} is a folder: give one folder, or image files")
        frames = [_read_image(p) for p in paths]
    if not frames:
        raise DataError("the input holds no frames")
    shapes = {f.shape for f in frames}
    if len(shapes) > 1:
        first = frames[0].shape
        odd = next(i for i, f in enumerate(frames) if f.shape != first)
        raise DataError(f"frames differ in size: frame 0 is {first[1]}x{first[0]}, "
                        f"frame {odd} is {frames[odd].shape[1]}x{frames[odd].shape[0]}")
    if len(frames) < min_frames:
        raise DataError(f"{len(frames)} frames given; the temporal filter needs at least "
                        f"{min_frames}")
    return np.stack(frames)


def heat_rgb(frame: np.ndarray, ttc: np.ndarray, lo: float, hi: float,
             alpha: float = 0.55) -> np.ndarray:
    """Figure 6 overlay: TTC clamped to [lo, hi], red short, blue long, invalid uncoloured."""
    from matplotlib import colormaps

    base = np.repeat(frame[..., None], 3, axis=2).astype(np.float64) / 255.0
    t = np.clip(ttc, lo, hi)
    ok = np.isfinite(t)
    rgb = colormaps["jet_r"]((np.where(ok, t, hi) - lo) / (hi - lo))[..., :3]
    out = np.where(ok[..., None], (1 - alpha) * base + alpha * rgb, base)
    return (out * 255).round().astype(np.uint8)


def write_overlay(path: str, frames: list[np.ndarray], fps: float) -> None:
    """Write RGB frames as a video (by suffix) or as numbered PNGs in a folder."""
    p = Path(path)
    if p.suffix.lower() in VIDEO_SUFFIXES:
        import imageio_ffmpeg
        p.parent.mkdir(parents=True, exist_ok=True)
        h, w = frames[0].shape[:2]
        h, w = h - h % 2, w - w % 2  # most encoders need even sizes
        gen = imageio_ffmpeg.write_frames(str(p), (w, h), fps=fps, codec="libx264",
                                          macro_block_size=1, quality=8)
        try:
            gen.send(None)
            for f in frames:
                gen.send(np.ascontiguousarray(f[:h, :w]))
        finally:
            gen.close()
    else:
        p.mkdir(parents=True, exist_ok=True)
        for i, f in enumerate(frames):
            Image.fromarray(f).save(p / f"overlay_{i:05d}.png")
