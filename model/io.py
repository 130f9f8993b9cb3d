"""Users' frame sequences in (images, folders, videos) and TTC overlays out."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from PIL import Image

from .data import DataError, load_gray

__all__ = ["read_frames", "write_overlay", "heat_rgb", "overlay_frame", "IMAGE_SUFFIXES",
           "VIDEO_SUFFIXES"]

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".ras"}
VIDEO_SUFFIXES = {".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg"}


def _natural_key(p: Path, signed: bool = False):
    pat = r"(-?\d+)" if signed else r"(\d+)"
    return [int(t) if i % 2 else t for i, t in enumerate(re.split(pat, p.name))]


def _sorted_frames(files: list[Path]) -> list[Path]:
    """Natural order; a ``-`` before a number is its sign when the folder also holds
    the same name without it (``nasa.-1 .. nasa.-9, nasa.0 .. nasa.27``)."""
    names = {p.name for p in files}
    signed = any(re.sub(r"-(?=\d)", "", n, count=1) in names for n in names
                 if re.search(r"-\d", n))
    return sorted(files, key=lambda p: _natural_key(p, signed))


def _is_image(p: Path) -> bool:
    """An image by its name, or by its content (a file PIL recognises: Sun raster
    ``nasa.0`` and the like)."""
    if p.suffix.lower() in IMAGE_SUFFIXES:
        return True
    if p.suffix.lower() in VIDEO_SUFFIXES:
        return False
    try:
        with Image.open(p):
            return True
    except (OSError, ValueError, Image.DecompressionBombError):
        return False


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


def read_frames(inputs: list[str], min_frames: int = 1, warn=None) -> np.ndarray:
    """Gray uint8 frames ``(n, H, W)`` from image files, one folder, or one video.

    A folder's images are read in natural order; its other files (a README, notes) are
    skipped, and ``warn`` (a callable, if given) is told so in one line.  A folder
    holding no image but one video reads the video.
    """
    if not inputs:
        raise DataError("no input frames given")
    paths = [Path(s) for s in inputs]
    for p in paths:
        if not p.exists():
            raise DataError(f"no such file or folder: {p}")
    if len(paths) == 1 and paths[0].is_dir():
        folder = paths[0]
        files = [q for q in folder.iterdir() if q.is_file() and not q.name.startswith(".")]
        if not files:
            raise DataError(f"folder {folder} is empty")
        images = _sorted_frames([q for q in files if _is_image(q)])
        videos = [q for q in files if q.suffix.lower() in VIDEO_SUFFIXES]
        if not images and len(videos) == 1:
            images = videos
        if not images:
            raise DataError(f"folder {folder} holds no images")
        skipped = sorted(q.name for q in files if q not in images)
        if skipped and warn is not None:
            names = ", ".join(skipped[:3]) + (f" and {len(skipped) - 3} more"
                                               if len(skipped) > 3 else "")
            warn(f"skipped {len(skipped)} file{'s' if len(skipped) > 1 else ''} that "
                 f"{'are' if len(skipped) > 1 else 'is'} not an image in {folder}: {names}")
        paths = images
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
    """Figure 6 overlay: TTC clamped to [lo, hi], red short, blue long, invalid uncoloured.
    A TTC map on a probe grid (``Config.stride`` s: grid point (i, j) at pixel (s i, s j))
    colours the s x s pixels from its point down and to the right."""
    from matplotlib import colormaps

    if ttc.shape != frame.shape:
        sy, sx = -(-frame.shape[0] // ttc.shape[0]), -(-frame.shape[1] // ttc.shape[1])
        ttc = np.repeat(np.repeat(ttc, sy, 0), sx, 1)[:frame.shape[0], :frame.shape[1]]

    base = np.repeat(frame[..., None], 3, axis=2).astype(np.float64) / 255.0
    t = np.clip(ttc, lo, hi)
    ok = np.isfinite(t)
    rgb = colormaps["jet_r"]((np.where(ok, t, hi) - lo) / (hi - lo))[..., :3]
    out = np.where(ok[..., None], (1 - alpha) * base + alpha * rgb, base)
    return (out * 255).round().astype(np.uint8)


def _font(size: int):
    from PIL import ImageFont
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError):      # Pillow without FreeType: the fixed bitmap font
        return ImageFont.load_default()


def overlay_frame(frame: np.ndarray, ttc: np.ndarray, lo: float, hi: float,
                  global_ttc: float, label: str | None = None) -> np.ndarray:
    """:func:`heat_rgb` with a colour bar (``lo`` .. ``hi`` s, short at the bottom) at
    the right and, below, the frame's global TTC (``label`` before it, e.g. the frame
    number).  RGB uint8, taller and wider than ``frame``."""
    from matplotlib import colormaps
    from PIL import ImageDraw

    heat = heat_rgb(frame, ttc, lo, hi)
    h, w = heat.shape[:2]
    fs = max(9, min(24, h // 16))
    font = _font(fs)
    pad = max(2, fs // 3)
    bar_w = max(6, fs)
    ticks = [lo] + [float(t) for t in range(int(np.ceil(lo)), int(hi) + 1) if t > lo]
    text_w = max(int(np.ceil(font.getlength(f"{t:g} s"))) for t in ticks)
    panel = pad + bar_w + pad + text_w + pad
    cap = fs + 2 * pad
    out = Image.new("RGB", (w + panel, h + cap), (255, 255, 255))
    out.paste(Image.fromarray(heat), (0, 0))
    # colour bar: hi at the top, lo at the bottom, inset by half a line for the labels
    y0, y1 = fs // 2 + pad, h - fs // 2 - pad
    if y1 - y0 >= 4:
        v = np.linspace(1.0, 0.0, y1 - y0)
        col = (colormaps["jet_r"](v)[:, :3] * 255).round().astype(np.uint8)
        out.paste(Image.fromarray(np.repeat(col[:, None], bar_w, axis=1)), (w + pad, y0))
    draw = ImageDraw.Draw(out)
    for t in ticks:
        y = y1 - (t - lo) / (hi - lo) * (y1 - y0)
        draw.line([(w + pad + bar_w, y), (w + pad + bar_w + pad // 2 + 1, y)], fill=(0, 0, 0))
        draw.text((w + 2 * pad + bar_w, y), f"{t:g} s", fill=(0, 0, 0), font=font, anchor="lm")
    g = "no valid pixel" if not np.isfinite(global_ttc) else f"{global_ttc:.2f} s"
    text = (f"{label}  " if label else "") + f"global TTC {g}"
    draw.text((pad, h + pad), text, fill=(0, 0, 0), font=font)
    return np.asarray(out)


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
