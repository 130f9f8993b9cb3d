"""DoG stage (rtl/dog.py) against tauflow.model.fixed.dog, bit for bit.

Two tiers: amaranth.sim on tiny frames of the small configuration, and cocotb +
Verilator on the emitted Verilog (small configuration on 40 x 24, the full 41-tap
configuration on 96 x 64), each under no, periodic and seeded random stalls on input and
output, two consecutive frames per run (a Middlebury crop, then random pixels with
saturating dots), every output beat compared with the model.
"""

from __future__ import annotations

import numpy as np
import pytest

from tauflow.model import data, fixed
from tauflow.model.config import DEFAULT, small_config
from tauflow.rtl.dog import DoG
from tauflow.rtl.layouts import dog_layout, pixel_layout
from tauflow.sim import runner

from conftest import record_beats
from rtl_bench import STALL_PARAMS, STALLS, cycles_per_pixel, frame_beats, run_cocotb, run_stream

CONFIGS = {"small": small_config(), "default": DEFAULT}


def _expected(frames, cfg):
    d = fixed.dog(frames, cfg)
    return frame_beats({"dog": d}, frames.shape[1:], len(frames))


def test_dog_cycles_per_pixel():
    assert DoG.cycles_per_pixel(cfg=DEFAULT) == 25 <= 65
    assert DoG.cycles_per_pixel(cfg=DEFAULT, mults=5) == 5
    assert DoG.cycles_per_pixel(cfg=DEFAULT, mults=25) == 1
    assert DoG.cycles_per_pixel(cfg=small_config()) == 8
    assert DoG.cycles_per_pixel(cfg=small_config(), mults=8) == 1


# --- amaranth.sim ----------------------------------------------------------------------

@pytest.mark.parametrize("stall", STALL_PARAMS)
@pytest.mark.parametrize("mults", [1, 3, 8])
def test_dog_amaranth_small(stall, mults):
    cfg = small_config()
    rng = np.random.default_rng(1)
    h, w = 7, 11
    frames = rng.integers(0, 256, size=(2, h, w), dtype=np.uint8)
    frames[1, :3] = 255
    frames[1, 3:] = 0
    dut = DoG(cfg=cfg, width=w, height=h, mults=mults)
    beats = frame_beats({"pixel": frames}, (h, w), 2)
    got, _ = run_stream(dut, beats, len(beats), stall_in=stall, stall_out=stall, seed=3)
    assert got == _expected(frames, cfg)
    record_beats(len(got))


def extreme_frame(cfg, h: int, w: int) -> np.ndarray:
    """A frame of the two DoG extremes: around ``(h // 2, w // 4)`` white where the 2-D
    kernel ``g1 g1' - g2 g2'`` is positive and black elsewhere (the largest accumulator),
    around ``(h // 2, 3 w // 4)`` the opposite (the smallest); random pixels between."""
    tp = fixed.taps(cfg)
    k = np.outer(tp.dog1, tp.dog1) - np.outer(tp.dog2, tp.dog2)
    r = cfg.dog_size // 2
    frame = np.random.default_rng(5).integers(0, 256, size=(h, w)).astype(np.uint8)
    for cx, hi in ((w // 4, k > 0), (3 * w // 4, k < 0)):
        frame[h // 2 - r:h // 2 + r + 1, cx - r:cx + r + 1] = np.where(hi, 255, 0)
    return frame


@pytest.mark.parametrize("mults", [1, 8])
def test_dog_amaranth_limits(mults):
    """Full-swing input that saturates the DoG word at both ends (``tauflow fixed
    bounds``: the DoG output saturates), bit for bit with the model, under random
    stalls; the model's output reaches ``fx.dog.min`` and ``fx.dog.max`` (many pixels
    each), so a clamp to any other value differs."""
    cfg = small_config()
    h, w = 2 * (cfg.dog_size // 2) + 3, 4 * (cfg.dog_size // 2) + 8
    frames = np.stack([extreme_frame(cfg, h, w), 255 - extreme_frame(cfg, h, w)])
    want = fixed.dog(frames, cfg)
    lo, hi = cfg.fx.dog.min, cfg.fx.dog.max
    assert (want == lo).sum() >= 2 and (want == hi).sum() >= 2, (want.min(), want.max())
    dut = DoG(cfg=cfg, width=w, height=h, mults=mults)
    beats = frame_beats({"pixel": frames}, (h, w), 2)
    got, _ = run_stream(dut, beats, len(beats), stall_in="random", stall_out="random", seed=9)
    assert got == frame_beats({"dog": want}, (h, w), 2)
    record_beats(len(got))


def test_dog_amaranth_latency():
    """At one cycle per pixel the output of (y, x) trails the input of (y + r, x + r) by
    the documented minimum (more where padding steps intervene)."""
    cfg = small_config()
    h, w, r = 12, 16, cfg.dog_size // 2
    frames = np.random.default_rng(4).integers(0, 256, size=(1, h, w), dtype=np.uint8)
    beats = frame_beats({"pixel": frames}, (h, w), 1)
    run_stream(DoG(cfg=cfg, width=w, height=h, mults=8), beats, len(beats))
    t_in, t_out = (t.reshape(h, w) for t in run_stream.last_cycles)
    lat = t_out[:h - r, :w - r] - t_in[r:, r:]
    assert lat.min() == DoG.min_latency(mults=8) and lat.max() <= lat.min() + 2 * r


def test_dog_amaranth_wide_frame_banked(monkeypatch):
    """A frame wider than ``DEEPEST_UNBANKED`` (its line memory in banks, rtl/line_window.py):
    bit for bit the model under random stalls, and cycle for cycle the single memory
    (the same input and output cycles of every beat)."""
    from tauflow.rtl import line_window
    cfg = small_config()
    h, w = 5, line_window.DEEPEST_UNBANKED + 76
    frames = np.random.default_rng(6).integers(0, 256, size=(2, h, w), dtype=np.uint8)
    beats = frame_beats({"pixel": frames}, (h, w), 2)
    runs = []
    for deepest in (line_window.DEEPEST_UNBANKED, 2 * w):
        monkeypatch.setattr(line_window, "DEEPEST_UNBANKED", deepest)
        got, _ = run_stream(DoG(cfg=cfg, width=w, height=h, mults=8), beats, len(beats),
                            stall_in="random", stall_out="random", seed=5)
        assert got == _expected(frames, cfg)
        runs.append([t.tolist() for t in run_stream.last_cycles])
    assert runs[0] == runs[1]
    record_beats(len(got))


def test_dog_amaranth_frame_smaller_than_window():
    cfg = small_config()          # 9 taps on a 3 x 4 frame: every output sees padding
    frames = np.random.default_rng(2).integers(0, 256, size=(2, 3, 4), dtype=np.uint8)
    beats = frame_beats({"pixel": frames}, (3, 4), 2)
    got, _ = run_stream(DoG(cfg=cfg, width=4, height=3), beats, len(beats))
    assert got == _expected(frames, cfg)
    record_beats(len(got))


# --- cocotb + Verilator ----------------------------------------------------------------

def dog_frames(h: int, w: int, seed: int) -> np.ndarray:
    """Two frames: a Middlebury crop, then random pixels with a field of isolated bright
    dots on black and dark dots on white (the DoG saturates on them)."""
    img = data.eval_image(data.EVAL_IMAGES[3])
    y0, x0 = (img.shape[0] - h) // 2, (img.shape[1] - w) // 2
    natural = img[y0:y0 + h, x0:x0 + w].astype(np.uint8)
    rng = np.random.default_rng(seed)
    rand = rng.integers(0, 256, size=(h, w)).astype(np.uint8)
    dots = np.zeros((h, w), np.uint8)
    dots[::4, ::4] = 255
    dots[:, w // 2:] = 255
    dots[2::4, w // 2 + 2::4] = 0
    rand[h // 2:] = dots[h // 2:]
    return np.stack([natural, rand])


SETS = [  # (config, width, height, mults)
    ("small", 40, 24, 1),
    ("small", 40, 24, 8),
    ("default", 96, 64, 1),
    ("default", 96, 64, 25),
]


def _params():
    for c, w, h, m in SETS:
        for stall in STALLS:
            # 25 cycles per pixel on 96 x 64 under stretched stalls: about a minute each;
            # the fast full-size set is another long Verilator build (small m8 covers it)
            slow = c == "default" and (m == 25 or stall != "none")
            yield pytest.param(c, w, h, m, stall, id=f"{c}-{w}x{h}-m{m}-{stall}",
                               marks=[pytest.mark.slow] if slow else [])


@pytest.mark.parametrize("config,width,height,mults,stall", list(_params()))
def test_dog_cocotb(config, width, height, mults, stall):
    cfg = CONFIGS[config]
    frames = dog_frames(height, width, seed=7)
    want = fixed.dog(frames, cfg)
    cyc = DoG.cycles_per_pixel(cfg=cfg, mults=mults)
    res = run_cocotb(
        DoG(cfg=cfg, width=width, height=height, mults=mults),
        name=f"dog-{config}-{width}x{height}-m{mults}",
        layout_in=pixel_layout(cfg), layout_out=dog_layout(cfg),
        inputs={"pixel": frames}, outputs={"dog": want}, stall=stall, scale=cyc)
    if stall == "none":
        # cyc per pixel, plus the padding steps: r lines per frame, ~r columns per line
        r = cfg.dog_size // 2
        pad = r * width + 2 * height * r + 200
        cpp = cycles_per_pixel(res)
        print(f"DoG {config} {width}x{height} mults={mults}: {cpp:.2f} cycles/pixel")
        assert cpp <= cyc + pad / (width * height)


@pytest.mark.parametrize("config,mults,width", [("small", 1, 96), ("default", 1, 96),
                                               ("default", 25, 96), ("small", 8, 1100)])
def test_dog_lint(config, mults, width):
    """Lint clean, also at a width whose line memory is banked (1100)."""
    runner.lint(DoG(cfg=CONFIGS[config], width=width, height=64, mults=mults),
                name=f"dog-{config}-m{mults}-w{width}")


@pytest.mark.slow
def test_dog_cocotb_full_frame_throughput():
    """The default configuration and multipliers on a whole 320 x 240 Middlebury frame:
    bit exact, and within the 65 cycles per pixel budget (25 + padding)."""
    cfg = DEFAULT
    h, w = cfg.image_size
    frame = data.eval_image(data.EVAL_IMAGES[3]).astype(np.uint8)[None]
    res = run_cocotb(DoG(cfg=cfg, width=w, height=h), name=f"dog-default-{w}x{h}-m1",
                     layout_in=pixel_layout(cfg), layout_out=dog_layout(cfg),
                     inputs={"pixel": frame}, outputs={"dog": fixed.dog(frame, cfg)},
                     stall="none")
    cpp = cycles_per_pixel(res)
    print(f"DoG default {w}x{h} mults=1: {cpp:.3f} cycles/pixel")
    assert cpp <= 26 <= 65
