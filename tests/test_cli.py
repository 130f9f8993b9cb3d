"""The ``tauflow`` command on users' data: outputs, and one-line errors on bad input."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from tauflow.model.config import DEFAULT


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "tauflow.model.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=600)


def _frames(folder, n, size=(48, 64), start=0):
    folder.mkdir(parents=True, exist_ok=True)
    from scipy import ndimage
    rng = np.random.default_rng(0)
    noise = ndimage.gaussian_filter(rng.normal(size=(size[0], size[1] + 2 * n)), 1.5)
    base = np.clip(128 + 400 * noise, 0, 255).astype(np.uint8)
    for k in range(n):
        Image.fromarray(base[:, k: k + size[1]]).save(folder / f"f{start + k}.png")
    return folder


def _one_line_error(r):
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tauflow: error:"), r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("args", [["ttc", "--noise", "-1"], ["ttc", "--noise", "x"],
                                  ["ttc", "--noise", "4", "--flicker", "1.5"],
                                  ["flow", "--noise", "4"]])
def test_bad_noise_arguments(tmp_path, args):
    r = run("eval", *args, "--out", tmp_path / "e")
    _one_line_error(r)
    assert "noise" in r.stderr or "flicker" in r.stderr or "fraction" in r.stderr
    assert not (tmp_path / "e").exists()


def test_missing_file(tmp_path):
    r = run("flow", tmp_path / "nope.png", "--out", tmp_path / "o.npz")
    _one_line_error(r)
    assert "no such file" in r.stderr


def test_empty_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    _one_line_error(run("ttc", tmp_path / "empty", "--out", tmp_path / "o.npz"))


def test_too_few_frames(tmp_path):
    d = _frames(tmp_path / "few", DEFAULT.nt - 1)
    r = run("flow", d, "--out", tmp_path / "o.npz")
    _one_line_error(r)
    assert f"at least {DEFAULT.nt}" in r.stderr
    assert not (tmp_path / "o.npz").exists()


def test_mixed_sizes(tmp_path):
    d = _frames(tmp_path / "mixed", DEFAULT.nt)
    Image.fromarray(np.zeros((10, 10), np.uint8)).save(d / "f99.png")
    r = run("flow", d, "--out", tmp_path / "o.npz")
    _one_line_error(r)
    assert "differ in size" in r.stderr


def test_unreadable_image(tmp_path):
    d = _frames(tmp_path / "bad", DEFAULT.nt)
    (d / "f3.png").write_bytes(b"garbage")
    _one_line_error(run("ttc", d, "--out", tmp_path / "o.npz"))


def test_unreadable_video(tmp_path):
    (tmp_path / "v.mp4").write_bytes(b"\x00" * 100)
    _one_line_error(run("ttc", tmp_path / "v.mp4", "--out", tmp_path / "o.npz"))


def test_flow_and_ttc_outputs(tmp_path):
    n = DEFAULT.nt + 1
    d = _frames(tmp_path / "ok", n, size=(96, 104))
    r = run("flow", d, "--out", tmp_path / "flow.npz", "--json")
    assert r.returncode == 0, r.stderr
    lines = [json.loads(x) for x in r.stdout.splitlines()]
    assert [x["frame"] for x in lines] == [n - 2, n - 1]
    with np.load(tmp_path / "flow.npz") as z:
        assert z["vx"].shape == (2, 96, 104) and z["vx"].dtype == np.float32
        assert z["valid"].dtype == bool and list(z["frame"]) == [n - 2, n - 1]
        # The content moves 1 px/frame to the left; the interior is valid.
        v = z["valid"][0]
        assert v.any() and not v[: DEFAULT.margin].any()
        assert abs(np.median(z["vx"][0][v]) + 1.0) < 0.3
    # Then on the probe grid: half the rows and columns, the overlay the camera frame's.
    shapes = []
    for stride, (gh, gw) in ((1, (96, 104)), (2, (48, 52))):
        r = run("ttc", d, "--out", tmp_path / f"ttc{stride}.npz", "--fps", "25",
                "--stride", str(stride), "--overlay", tmp_path / f"ov{stride}")
        assert r.returncode == 0, r.stderr
        with np.load(tmp_path / f"ttc{stride}.npz") as z:
            assert z["ttc"].shape == (2, gh, gw)
            assert np.isnan(z["ttc"][~z["valid"]]).all()
        pngs = sorted((tmp_path / f"ov{stride}").glob("*.png"))
        assert len(pngs) == 2
        # the heat map, a colour bar at its right and the global TTC under it
        ov = np.asarray(Image.open(pngs[0]))
        assert ov.shape[0] > 96 and ov.shape[1] > 104 and ov.shape[2] == 3
        shapes.append(ov.shape)
    assert shapes[0] == shapes[1]


def test_overlay_colour_bar_and_global_ttc():
    from tauflow.model.io import overlay_frame
    frame = np.full((120, 160), 100, np.uint8)
    t = np.full((120, 160), 2.0)
    a = overlay_frame(frame, t, 0.5, 5.0, 2.0, label="frame 7")
    b = overlay_frame(frame, t, 0.5, 5.0, 4.25, label="frame 7")
    c = overlay_frame(frame, t, 0.5, 5.0, float("nan"))
    assert a.shape == b.shape and a.shape[0] > 120 and a.shape[1] > 160
    assert np.array_equal(a[:120, :160], b[:120, :160])       # the same heat map
    assert not np.array_equal(a[120:], b[120:])               # another number under it
    assert not np.array_equal(a[120:], c[120:])
    bar = a[:120, 160:].reshape(-1, 3).astype(int)
    red = (bar[:, 0] > 150) & (bar[:, 2] < 80)
    blue = (bar[:, 2] > 150) & (bar[:, 0] < 80)
    assert red.sum() > 20 and blue.sum() > 20
    rows_red = np.nonzero(((a[:120, 160:, 0] > 150) & (a[:120, 160:, 2] < 80)).any(1))[0]
    rows_blue = np.nonzero(((a[:120, 160:, 2] > 150) & (a[:120, 160:, 0] < 80)).any(1))[0]
    assert rows_red.mean() > rows_blue.mean()                 # short (red) at the bottom
    dark = (a[120:] < 60).all(axis=2)
    assert dark.sum() > 30                                    # the caption's text


def test_folder_skips_files_that_are_not_images(tmp_path):
    d = _frames(tmp_path / "seq", DEFAULT.nt)
    (d / "README.md").write_text("# my frames\n")
    r = run("flow", d, "--out", tmp_path / "o.npz", "--quiet")
    assert r.returncode == 0, r.stderr
    warn = [ln for ln in r.stderr.splitlines() if ln.startswith("tauflow: warning:")]
    assert len(warn) == 1 and "README.md" in warn[0] and "not an image" in warn[0]
    assert "Traceback" not in r.stderr
    (tmp_path / "none").mkdir()
    (tmp_path / "none" / "notes.txt").write_text("x")
    _one_line_error(run("flow", tmp_path / "none", "--out", tmp_path / "o.npz"))


def test_frame_files_read_by_content_and_signed_numbers(tmp_path):
    """Barron's sequences name frames ``nasa.-9 .. nasa.27`` (Sun raster, no suffix)."""
    from tauflow.model.io import read_frames
    d = tmp_path / "nasa"
    d.mkdir()
    for k in range(-3, 12):
        Image.fromarray(np.full((8, 10), 100 + k, np.uint8)).save(d / f"nasa.{k}", format="PNG")
    (d / "README.txt").write_text("data")
    seen = []
    frames = read_frames([str(d)], warn=seen.append)
    assert frames[:, 0, 0].tolist() == [100 + k for k in range(-3, 12)]
    assert len(seen) == 1 and "README.txt" in seen[0]
    # a '-' that is no sign keeps the plain order
    e = tmp_path / "plain"
    e.mkdir()
    for k in range(1, 12):
        Image.fromarray(np.full((8, 10), k, np.uint8)).save(e / f"frame-{k:02d}.png")
    assert read_frames([str(e)])[:, 0, 0].tolist() == list(range(1, 12))


def test_bench_prints_the_rate(tmp_path):
    r = run("bench", "--frames", "1", "--no-previous")
    assert r.returncode == 0, r.stderr
    assert "float model:" in r.stdout and "frames/s at 320x240" in r.stdout
    assert "previous" not in r.stdout
    r = run("bench", "--frames", "1", "--model", "fixed")
    assert r.returncode == 0, r.stderr
    assert re.search(r"fixed model: [0-9.]+ frames/s at 320x240 .*previous NumPy stream "
                     r"[0-9.]+ frames/s .*; [0-9.]+x$", r.stdout.strip()), r.stdout


# imageio-ffmpeg leaves its ffmpeg subprocess's pipe objects to the garbage collector,
# which reports them as unclosed files; they are closed, and the leak is not ours.
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_video_roundtrip(tmp_path):
    from tauflow.model import io as tio
    rgb = [np.full((32, 48, 3), 10 * k, np.uint8) for k in range(DEFAULT.nt)]
    tio.write_overlay(str(tmp_path / "v.mp4"), rgb, 30.0)
    frames = tio.read_frames([str(tmp_path / "v.mp4")], min_frames=DEFAULT.nt)
    assert frames.shape == (DEFAULT.nt, 32, 48) and frames.dtype == np.uint8
    assert abs(int(frames[5].mean()) - 50) <= 3


def test_fixed_model_on_users_frames_matches_float_closely(tmp_path):
    n = DEFAULT.nt
    d = _frames(tmp_path / "ok", n, size=(96, 104))
    for kind in ("float", "fixed"):
        r = run("flow", d, "--out", tmp_path / f"{kind}.npz", "--model", kind)
        assert r.returncode == 0, r.stderr
    with np.load(tmp_path / "float.npz") as a, np.load(tmp_path / "fixed.npz") as b:
        assert np.array_equal(a["valid"], b["valid"])
        v = a["valid"]
        assert v.any()
        assert np.abs(a["vx"][v] - b["vx"][v]).mean() < 0.05
        # fixed-point flow is a whole number of LSBs
        q = b["vx"] * 2.0**DEFAULT.fx.flow.frac
        assert np.array_equal(q, np.rint(q))


def test_fixed_commands(tmp_path):
    r = run("fixed", "ops")
    assert r.returncode == 0, r.stderr
    from tauflow.model.fixed import op_counts
    total = op_counts(DEFAULT)["used_total"][0]
    totals = [ln.split() for ln in r.stdout.splitlines() if ln.strip().startswith("total")]
    assert int(totals[1][1]) == total and int(totals[0][1]) > 4 * total
    assert "multipliers at 65 cycles/pixel" in r.stdout
    r = run("fixed", "bounds")
    assert r.returncode == 0 and "(all accumulators < 2**47: True)" in r.stdout
    r = run("fixed", "image", "--out", tmp_path / "img")
    assert r.returncode == 0, r.stderr
    hexes = sorted((tmp_path / "img").glob("tree_*.hex"))
    assert len(hexes) == DEFAULT.n_trees
    # The bytes printed are the words written: each hex line one word of the node word.
    words = sum(len(h.read_text().splitlines()) for h in hexes)
    m = re.search(r"node memory: ([\d,]+) nodes of (\d+) bits = ([\d,]+) bytes used", r.stdout)
    assert m, r.stdout
    assert int(m[1].replace(",", "")) == words
    assert int(m[3].replace(",", "")) == round(words * int(m[2]) / 8) <= 85_000
    _one_line_error(run("fixed", "sweep", "--only", "no such variant"))

