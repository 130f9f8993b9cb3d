"""Beat accounting for the RTL tests.

The RTL tests compare every output beat of a simulation with the fixed-point model (or,
for the framer and the frame store, with the reference of their rule) by exact equality.
The compare helpers call :func:`record_beats` (``from conftest import record_beats``) once
a comparison has passed, with the number of beats compared; where a test checks its
output beat count against the expected count, :func:`record_count` records the beats
lost or invented just before that check (nothing when the counts agree).  Helpers that
count the differing beats of a failing comparison record them before they raise.

The counts travel with the test's reports as ``user_properties`` (so they reach the
pytest-xdist controller); the session ends with one line

    beats compared with the model: 12,345,678 in 321 tests (0 differing, 0 lost or
    invented); per file: test_rtl_core.py 1,234,567 in 12, ...

and the same figures in ``build/test-beats.json`` (``failed``: failed tests of the files
that record beats and of ``tests/test_rtl_*.py``; a failing compare usually raises
before it records anything).
"""

from __future__ import annotations

import json
from collections import defaultdict

import pytest

__all__ = ["record_beats", "record_count"]

#: The ``user_properties`` name of one recorded comparison.
KEY = "beats_compared"

_running: list = []          # the test item whose call phase runs now (this process)


def record_beats(n_compared, n_lost=0, n_invented=0, n_differing=0) -> None:
    """Record one comparison of ``n_compared`` output beats with the model in the running
    test (``n_lost`` / ``n_invented``: expected beats missing from / extra beats in the
    output, ``n_differing``: compared beats that differed).  Outside a test: nothing."""
    if not _running:
        return
    _running[-1].user_properties.append(
        (KEY, {"compared": int(n_compared), "lost": int(n_lost),
               "invented": int(n_invented), "differing": int(n_differing)}))


def record_count(n_got, n_want) -> None:
    """Before a test's check of its output beat count: record ``n_want - n_got`` lost or
    ``n_got - n_want`` invented beats (nothing when the counts agree)."""
    n_got, n_want = int(n_got), int(n_want)
    if n_got != n_want:
        record_beats(0, n_lost=max(0, n_want - n_got), n_invented=max(0, n_got - n_want))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    _running.append(item)
    try:
        return (yield)
    finally:
        _running.pop()


_FIELDS = ("beats", "tests", "compares", "lost", "invented", "differing", "failed")


class BeatTally:
    """Controller-side plugin: sums the recorded comparisons of every ``call`` report."""

    def __init__(self, config):
        self.config = config
        self.files = defaultdict(lambda: dict.fromkeys(_FIELDS, 0))

    def pytest_runtest_logreport(self, report):
        if report.when != "call":
            return
        recs = [v for k, v in report.user_properties if k == KEY]
        path = report.nodeid.split("::", 1)[0]
        if not recs:
            if report.failed and path.rsplit("/", 1)[-1].startswith("test_rtl_"):
                self.files[path]["failed"] += 1
            return
        f = self.files[path]
        f["tests"] += 1
        f["compares"] += len(recs)
        f["beats"] += sum(r["compared"] for r in recs)
        for k in ("lost", "invented", "differing"):
            f[k] += sum(r[k] for r in recs)
        f["failed"] += int(report.failed)

    def pytest_terminal_summary(self, terminalreporter, exitstatus):
        # Nothing to say (and build/test-beats.json left alone) when no test recorded
        # beats and no RTL test failed (other tests only, --collect-only).
        if not self.files:
            return
        files = dict(sorted(self.files.items()))
        t = {k: sum(f[k] for f in files.values()) for k in _FIELDS}
        per = ", ".join(f"{p.removeprefix('tests/')} {f['beats']:,} in {f['tests']}"
                        + (f" ({f['failed']} failed)" if f["failed"] else "")
                        for p, f in files.items())
        line = (f"beats compared with the model: {t['beats']:,} in {t['tests']} tests "
                f"({t['differing']} differing, {t['lost'] + t['invented']} lost or invented"
                + (f", {t['failed']} failed" if t["failed"] else "") + f"); per file: {per}")
        terminalreporter.write_sep("-", "beats compared")
        terminalreporter.write_line(line)
        out = self.config.rootpath / "build" / "test-beats.json"
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(json.dumps({"summary": line, "total": t, "files": files,
                                       "exitstatus": int(exitstatus)}, indent=1) + "\n")
        except OSError as e:
            terminalreporter.write_line(f"(could not write {out}: {e})")


def pytest_configure(config):
    # Not on pytest-xdist workers: their reports reach the controller's hooks.
    if not hasattr(config, "workerinput"):
        config.pluginmanager.register(BeatTally(config), "tauflow-beat-tally")
