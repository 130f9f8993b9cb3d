"""The C driver (driver/c/): compiled with ``-Wall -Wextra -Werror -pedantic`` against the
header generated from the register description, with each back end (bare metal, Linux
UIO and ``/dev/mem``); over a tracing back end (tests/c/trace_main.c) its register
traffic for probe, threshold, status and interrupt registers, forest load and a frame
wait is exactly
the Python driver's (which the core benches run against the RTL); the Linux back end
maps a window of a file at a page-unaligned base and its writes land there.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from tauflow.driver import DriverTimeout, Tauflow
from tauflow.model.nodemem import QuantForest
from tauflow.rtl.regmap import ID, VERSION, core_map
from tauflow.tools import regs as regs_files

from helpers import small_forest

ROOT = Path(__file__).resolve().parent.parent
CDIR = ROOT / "driver" / "c"
CFLAGS = ["-std=c11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O1"]


def cc(out: Path, sources, regs: Path, *, compile_only=False):
    cmd = ["cc", *CFLAGS, f"-I{CDIR}", f"-I{regs}", *map(str, sources), "-o", str(out)]
    if compile_only:
        cmd.insert(1, "-c")
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert not r.stderr.strip(), r.stderr
    return out


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """The small configuration's map, its generated files, and a core's read-only words."""
    cfg, forest = small_forest()
    rmap = core_map(cfg)
    tmp = tmp_path_factory.mktemp("cdrv")
    regs = regs_files.export(tmp / "regs", rmap)["c"].parent
    init = {r.offset: 0 for r in rmap}
    init[rmap["ID"].offset] = ID
    init[rmap["VERSION"].offset] = rmap["VERSION"].encode(major=VERSION[0], minor=VERSION[1])
    init[rmap["FRAME_SIZE"].offset] = rmap["FRAME_SIZE"].encode(width=40, height=32)
    init[rmap["BUILD"].offset] = rmap["BUILD"].encode(nt=cfg.nt, n_trees=cfg.n_trees, ddr=1,
                                                      ttc_code_bits=cfg.fx.ttc_code_bits)
    init[rmap["FOREST_STATUS"].offset] = rmap["FOREST_STATUS"].encode(writable=1)
    return cfg, forest, rmap, tmp, regs, init


@pytest.mark.parametrize("backend", ["baremetal", "linux"])
def test_compiles_warning_free(setup, backend):
    *_, tmp, regs, _ = setup
    obj = cc(tmp / f"{backend}.o", [CDIR / f"tauflow_io_{backend}.c"], regs,
             compile_only=True)
    drv = cc(tmp / f"drv-{backend}.o", [CDIR / "tauflow_drv.c"], regs, compile_only=True)
    assert obj.stat().st_size and drv.stat().st_size


class Trace:
    """The Python driver's back end with the C trace's log format (STATUS write 1 to
    clear, as there)."""

    def __init__(self, init, status: int):
        self.words, self.log, self.status = dict(init), [], status

    def read(self, offset):
        self.log.append(f"R {offset:x}")
        return self.words.get(offset, 0)

    def write(self, offset, value):
        self.log.append(f"W {offset:x} {value:x}")
        if offset == self.status:
            self.words[offset] = self.words.get(offset, 0) & ~value
        else:
            self.words[offset] = value

    def idle(self):
        self.log.append("I")


def test_same_traffic_as_the_python_driver(setup):
    cfg, forest, rmap, tmp, regs, init = setup
    words = QuantForest.from_forest(forest, cfg).words()
    code = (1 << (rmap["THRESHOLD_LO"]["code"].width + 2)) | 0x1234_5678
    (tmp / "init.txt").write_text("".join(f"{o:x} {v:x}\n" for o, v in init.items()))
    (tmp / "words.txt").write_text("".join(
        f"{len(t)} " + " ".join(f"{w:x}" for w in t) + "\n" for t in words))
    exe = cc(tmp / "trace", [ROOT / "tests" / "c" / "trace_main.c", CDIR / "tauflow_drv.c"],
             regs)
    out = subprocess.run([str(exe), str(tmp / "init.txt"), str(tmp / "words.txt"),
                          f"{code:x}"], capture_output=True, text=True, timeout=60, check=True)
    lines = out.stdout.splitlines()
    results = [ln for ln in lines if ln.startswith("= ")]
    assert results == ["= probe 0",
                       f"= info {VERSION[0]} 40 32 {cfg.nt} {cfg.n_trees} 1 "
                       f"{cfg.fx.ttc_code_bits}",
                       "= load 0", "= wait -6"]
    py = Trace(init, rmap["STATUS"].offset)
    drv = Tauflow(py, cfg)
    drv.probe()
    drv.set_threshold(code)
    drv.clear_status()
    drv.enable_irq("frame_done")
    drv.clear_irq()
    assert drv.load_forest(words) == sum(map(len, words))
    with pytest.raises(DriverTimeout):
        drv.wait_frame(max_polls=3)
    c_log = [ln for ln in lines if not ln.startswith("= ")]
    assert len(c_log) == len(py.log)
    bad = [k for k, (a, b) in enumerate(zip(c_log, py.log)) if a != b]
    assert not bad, f"first difference at access {bad[0]}: C {c_log[bad[0]]!r}, " \
                    f"Python {py.log[bad[0]]!r}"


def test_linux_devmem_backend(setup):
    """``tauflow_open_devmem`` on a file standing for /dev/mem, at a page-unaligned base:
    probe reads the preloaded words, set_threshold lands at the description's offsets."""
    cfg, _, rmap, tmp, regs, init = setup
    base = 0x1040
    img = np.zeros(0x2000 // 4, np.uint32)
    for o, v in init.items():
        img[(base + o) // 4] = v
    mem = tmp / "mem"
    mem.write_bytes(img.tobytes())
    main = tmp / "devmem_main.c"
    main.write_text(r'''
#include <stdio.h>
#include "tauflow_drv.h"
#include "tauflow_io_linux.h"
int main(int argc, char **argv)
{
    tauflow_dev_t dev;
    tauflow_info_t info;
    int err;
    (void)argc;
    if (tauflow_open_devmem(&dev, argv[1], 0x1040) != TAUFLOW_OK)
        return 3;
    err = tauflow_probe(&dev, &info);
    printf("%d %u %u\n", err, info.n_trees, info.width);
    tauflow_set_threshold(&dev, 0x300000007ull);
    tauflow_close(&dev);
    printf("%d\n", tauflow_open_devmem(&dev, "/nonexistent/mem", 0));
    return 0;
}
''')
    exe = cc(tmp / "devmem", [main, CDIR / "tauflow_drv.c", CDIR / "tauflow_io_linux.c"], regs)
    out = subprocess.run([str(exe), str(mem)], capture_output=True, text=True, timeout=60,
                         check=True)
    assert out.stdout.split("\n")[:2] == [f"0 {cfg.n_trees} 40", "-7"]
    got = np.frombuffer(mem.read_bytes(), np.uint32)
    assert got[(base + rmap["THRESHOLD_LO"].offset) // 4] == 7
    assert got[(base + rmap["THRESHOLD_HI"].offset) // 4] == 3
