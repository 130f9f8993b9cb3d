"""The mutant list of ``make mutate`` (tools/mutate.py) stays in step with the code:
each mutant's substring occurs exactly once in its file, planting it changes only that
line (in a copy), and each test it names exists.  ``make mutate`` itself (in ``make
regress``) runs the tests against the planted bugs."""

from __future__ import annotations

import re

import pytest

from tauflow.tools import mutate

NAMES = [m.name for m in mutate.MUTANTS]


def test_names_are_unique():
    assert len(set(NAMES)) == len(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_mutant_plants_one_line(name, tmp_path):
    m = next(m for m in mutate.MUTANTS if m.name == name)
    src = mutate.ROOT / m.file
    (tmp_path / m.file).parent.mkdir(parents=True)
    (tmp_path / m.file).write_text(src.read_text())
    mutate.plant(tmp_path, m)
    before, after = src.read_text().splitlines(), (tmp_path / m.file).read_text().splitlines()
    changed = [k for k, (a, b) in enumerate(zip(before, after)) if a != b]
    assert len(before) == len(after) and len(changed) == 1
    assert m.new in after[changed[0]] and m.old in before[changed[0]]
    with pytest.raises(ValueError, match="occurs 0 times, not once"):
        mutate.plant(tmp_path, m.__class__(m.name, m.file, m.old + "\0", m.new, m.tests, ""))


@pytest.mark.parametrize("name", NAMES)
def test_mutant_tests_exist(name):
    m = next(m for m in mutate.MUTANTS if m.name == name)
    assert m.tests
    for node in m.tests:
        path, _, func = node.partition("::")
        func = func.split("[")[0]
        text = (mutate.ROOT / path).read_text()
        assert re.search(rf"^def {func}\(", text, re.M), node
