"""``make mutate``: plant each listed one-line bug in a scratch copy, run the tests that
should catch it, and fail if any survives.

Each :class:`Mutant` of :data:`MUTANTS` (the one list) names a file of the project, an
exact substring of one of its lines (it must occur exactly once in the file), its
replacement, and the pytest node ids that must fail with it.  For every mutant the tool
copies the project's files (``git ls-files``: tracked and untracked, not ignored, as
they are in the working tree) to ``<work>/<name>/``, plants the change there, and runs
``python -m pytest <tests>`` in that copy, one test process at a time.  The copy imports
its own ``tauflow`` (``<copy>/_pkg/tauflow`` links to the copy, first on
``PYTHONPATH``, ahead of the editable install), and its Verilator builds go to
``<work>/build`` (``TAUFLOW_BUILD``), shared by the mutants and kept between runs, so a
second ``make mutate`` rebuilds nothing while the RTL is unchanged.  The working tree
is never written; ``--list`` prints the mutants.

A mutant is *killed* when its tests fail (pytest exit status 1) and *survives* when they
pass; any other status (no test collected, a usage error, a stale list: the substring
not found once) is an *error*.  The tool prints one line per mutant and exits non-zero,
with one line per survivor or error, unless every mutant was killed.  The same tests run
unmutated in ``make regress`` (pytest over ``tests``), which is what makes a killed
mutant mean something; ``--baseline`` also runs them unmutated in a copy first.

Usage::

    python -m tauflow.tools.mutate [--only NAME ...] [--list] [--work DIR] [--baseline]

``make mutate`` runs it with the default ``--work build/mutate``; ``make regress`` runs
it after its pytest run (rather than as a ``slow`` test: under ``pytest -n 2`` a test
would run its own test processes and Verilator builds beside the other workers', and
the mutants mean something only once their tests have passed unmutated).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Mutant", "MUTANTS", "plant", "scratch_copy", "run_mutant", "main"]

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Mutant:
    """One planted bug: in ``file``, the line holding ``old`` (exactly once in the file)
    gets ``old`` replaced by ``new``; ``tests`` (pytest node ids, relative to the
    project) must fail; ``why``: the rule the tests pin."""

    name: str
    file: str
    old: str
    new: str
    tests: tuple[str, ...]
    why: str


CORE = "tests/test_rtl_core.py::"
DOG = "tests/test_rtl_dog.py::"
#: Full-swing tests of the stages whose output saturates (``tauflow fixed bounds``).
LIMITS = (DOG + "test_dog_amaranth_limits", "tests/test_rtl_spatial.py::test_spatial_amaranth_limits",
          "tests/test_rtl_divergence.py::test_smooth_amaranth_limits")

#: The mutants of ``make mutate``: the three of issue 18 first, then others.
MUTANTS: tuple[Mutant, ...] = (
    Mutant("threshold-at-once", "rtl/pipeline.py",
           "ft.threshold.eq(thr.o)", "ft.threshold.eq(self.threshold)",
           (CORE + "test_core_threshold_changes_at_a_frame_boundary",),
           "a threshold written mid-frame takes effect at a frame boundary"),
    Mutant("bank-flips-at-next-pixel", "rtl/frame_sync.py",
           "flip = pending & self.sof", "flip = pending",
           (CORE + "test_core_forest_rewritten_while_streaming",),
           "a committed forest becomes active at the next frame's first pixel"),
    Mutant("saturate-low-plus-one", "rtl/arith.py",
           "Mux(value < fmt.min, fmt.min,", "Mux(value < fmt.min, fmt.min + 1,",
           LIMITS,
           "saturation clamps to the format's lower limit"),
    Mutant("saturate-high-minus-one", "rtl/arith.py",
           "Mux(value > fmt.max, fmt.max, value)", "Mux(value > fmt.max, fmt.max - 1, value)",
           LIMITS,
           "saturation clamps to the format's upper limit"),
    Mutant("round-by-truncation", "rtl/arith.py",
           "return (value + (1 << (s - 1))) >> s", "return value >> s",
           (DOG + "test_dog_amaranth_limits",),
           "round_shift rounds to nearest (half up), not down"),
    Mutant("framer-line-one-short", "rtl/framer.py",
           "last_x = x == w - 1", "last_x = x == w - 2",
           ("tests/test_rtl_framer.py::test_framer_mends",),
           "the framer emits exactly width pixels per line"),
    Mutant("ttc-boundary-exclusive", "rtl/ttc_lut.py",
           "le.eq(Cat(*(d <= v for v in b[:-1])))", "le.eq(Cat(*(d < v for v in b[:-1])))",
           ("tests/test_rtl_ttc.py::test_ttc_lut",),
           "a smoothed divergence equal to a table boundary takes the boundary's code"),
    Mutant("bram-bank-select-early", "rtl/bram.py",
           "outs.append(Array(regs)[sel[1]])", "outs.append(Array(regs)[sel[0]])",
           ("tests/test_rtl_bram.py::test_banked_memory_reads",
            "tests/test_rtl_spatial.py::test_folded_amaranth_banked_line_memory"),
           "a banked line memory selects the bank of the read its registers hold"),
)


def plant(root: Path, m: Mutant) -> None:
    """Apply ``m`` to the copy at ``root``; ``ValueError`` if ``m.old`` does not occur
    exactly once in the file (the list is stale)."""
    path = root / m.file
    text = path.read_text()
    n = text.count(m.old)
    if n != 1:
        raise ValueError(f"{m.file}: {m.old!r} occurs {n} times, not once")
    path.write_text(text.replace(m.old, m.new))


def project_files(root: Path = ROOT) -> list[str]:
    """The project's files as the working tree has them (tracked and untracked, not
    ignored; deleted ones left out)."""
    out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others",
                          "--exclude-standard"], cwd=root, check=True,
                         capture_output=True).stdout.decode()
    return sorted({f for f in out.split("\0") if f and (root / f).is_file()})


def scratch_copy(dest: Path, root: Path = ROOT) -> Path:
    """A fresh copy of the project at ``dest``, importable as ``tauflow`` through
    ``dest/_pkg`` (put it first on ``PYTHONPATH``)."""
    if dest.exists():
        shutil.rmtree(dest)
    for f in project_files(root):
        (dest / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / f, dest / f)
    (dest / "_pkg").mkdir()
    (dest / "_pkg" / "tauflow").symlink_to("..", target_is_directory=True)
    return dest


def _env(copy: Path, build: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(copy / "_pkg")]
                                        + [p for p in [env.get("PYTHONPATH")] if p])
    env["TAUFLOW_BUILD"] = str(build)
    env["PYTHONHASHSEED"] = "0"
    env.pop("PYTEST_XDIST_WORKER", None)
    return env


def _pytest(copy: Path, build: Path, tests, log: Path) -> int:
    cmd = [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-x", "-q", *tests]
    with log.open("w") as f:
        return subprocess.run(cmd, cwd=copy, env=_env(copy, build), stdout=f,
                              stderr=subprocess.STDOUT).returncode


def run_mutant(m: Mutant, work: Path, *, baseline: bool = False) -> tuple[str, str]:
    """Plant ``m`` in a fresh copy under ``work`` and run its tests there: ``(outcome,
    detail)``, outcome ``"killed"``, ``"survived"`` or ``"error"``."""
    copy = scratch_copy(work / m.name)
    build = work / "build"
    if baseline:
        rc = _pytest(copy, build, m.tests, work / f"{m.name}.baseline.log")
        if rc != 0:
            return "error", f"its tests fail unmutated (pytest {rc}, {m.name}.baseline.log)"
    try:
        plant(copy, m)
    except ValueError as e:
        return "error", str(e)
    rc = _pytest(copy, build, m.tests, work / f"{m.name}.log")
    if rc == 1:
        return "killed", ""
    if rc == 0:
        return "survived", f"{m.file}: {m.old!r} -> {m.new!r} passes {' '.join(m.tests)}"
    return "error", f"pytest exit status {rc} ({m.name}.log)"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tauflow.tools.mutate",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--only", nargs="+", metavar="NAME", help="run only these mutants")
    p.add_argument("--list", action="store_true", help="list the mutants and exit")
    p.add_argument("--work", default=str(ROOT / "build" / "mutate"),
                   help="scratch folder (copies, logs, Verilator builds)")
    p.add_argument("--baseline", action="store_true",
                   help="first run each mutant's tests unmutated in its copy")
    a = p.parse_args(argv)
    chosen = list(MUTANTS)
    if a.only:
        names = {m.name for m in MUTANTS}
        bad = [n for n in a.only if n not in names]
        if bad:
            print(f"mutate: error: unknown mutant {bad[0]!r}; known: {', '.join(sorted(names))}",
                  file=sys.stderr)
            return 2
        chosen = [m for m in MUTANTS if m.name in a.only]
    if a.list:
        for m in chosen:
            print(f"{m.name}: {m.file}: {m.old!r} -> {m.new!r}; {', '.join(m.tests)}")
        return 0
    work = Path(a.work).resolve()
    work.mkdir(parents=True, exist_ok=True)
    failed = []
    for m in chosen:
        t0 = time.time()
        outcome, detail = run_mutant(m, work, baseline=a.baseline)
        print(f"{m.name}: {outcome} ({time.time() - t0:.0f} s)"
              + (f": {detail}" if detail else ""), flush=True)
        if outcome != "killed":
            failed.append(f"mutate: {outcome}: {m.name}: {detail}")
    for line in failed:
        print(line, file=sys.stderr)
    print(f"mutate: {len(chosen) - len(failed)} of {len(chosen)} mutants killed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
