"""Share Verilator's runtime objects between builds: the compiler wrapper named by
``OBJCACHE`` in ``verilated.mk`` (``$(OBJCACHE) $(CXX) ... -c -o X.o src.cpp``).

Every Verilator build compiles the same runtime sources (``verilated.cpp``,
``verilated_vpi.cpp``, ``verilated_dpi.cpp``, ``verilated_threads.cpp``: about 15 s at
``-Os`` here), and the test suite makes about a hundred builds.  This wrapper compiles a
source under ``$VERILATOR_ROOT/include`` once per command line and copies the object and
its ``.d`` file into later builds.  Rules:

- The cache key is the SHA-256 of the whole argument list (the output name replaced by a
  placeholder), the source's bytes and the compiler's ``--version``; any other flag, define
  or source change is a miss.
- Design sources (the build folder's ``Vtop*.cpp``, cocotb's ``verilator.cpp`` that
  includes ``Vtop.h``) and anything that is not a plain ``-c -o X.o Y.cpp`` compile run
  unchanged, uncached.
- The cache (``$TAUFLOW_OBJCACHE``, set by :func:`tauflow.sim.runner.toolchain_env`) is
  written under an exclusive lock and entries appear atomically (rename), so parallel
  pytest-xdist workers share it safely.

Run as ``python objcache.py <compiler> <args...>``; exits with the compiler's status.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path


def _cacheable(args: list[str]) -> tuple[Path, Path] | None:
    """(source, object) when ``args`` compiles one runtime source under
    ``$VERILATOR_ROOT/include``; else None."""
    root = os.environ.get("VERILATOR_ROOT")
    if not root or "-c" not in args or "-o" not in args:
        return None
    i = args.index("-o")
    if i + 1 >= len(args):
        return None
    obj = Path(args[i + 1])
    srcs = [a for a in args if a.endswith((".cpp", ".c"))]
    if len(srcs) != 1 or obj.suffix != ".o":
        return None
    src = Path(srcs[0]).resolve()
    inc = (Path(root) / "include").resolve()
    if inc not in src.parents:
        return None
    return src, obj


def _key(args: list[str], src: Path, obj: Path) -> str:
    h = hashlib.sha256()
    for a in args:
        h.update(("<obj>" if a == str(obj) else a).encode() + b"\0")
    h.update(src.read_bytes())
    v = subprocess.run([args[0], "--version"], capture_output=True, text=True)
    h.update(v.stdout.encode())
    return h.hexdigest()[:20]


def main(args: list[str]) -> int:
    found = _cacheable(args)
    cache = os.environ.get("TAUFLOW_OBJCACHE")
    if found is None or not cache:
        return subprocess.run(args).returncode
    src, obj = found
    dep = obj.with_suffix(".d")
    folder = Path(cache)
    folder.mkdir(parents=True, exist_ok=True)
    entry = folder / _key(args, src, obj)
    with open(folder / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (entry / "o").exists():
            rc = subprocess.run(args).returncode
            if rc != 0:
                return rc
            tmp = folder / f".{entry.name}.{os.getpid()}"
            tmp.mkdir()
            shutil.copyfile(obj, tmp / "o")
            if dep.exists():
                shutil.copyfile(dep, tmp / "d")
            os.replace(tmp, entry)
            return 0
    shutil.copyfile(entry / "o", obj)
    if (entry / "d").exists():
        shutil.copyfile(entry / "d", dep)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
