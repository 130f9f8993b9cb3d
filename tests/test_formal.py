"""Formal proofs of the handshake rules on the core's ports (``formal/prove.py``).

SymbiYosys in mode ``prove`` (basecase BMC plus k-induction) with every input free:
the Framer (the ``s_axis`` sink), the Registers (the ``s_axil`` slave, a small table of
every access kind and the core's own table), the DDR history's AXI4 master port
(``m_axi``, against a memory that obeys AXI4) and, ``slow``, the whole Core with the
Pipeline's stages cut (``m_axis`` from the Pipeline's result register, ``s_axil``
through the core's wiring).  Each property is shown able to fail: a mutant that
breaks it must give a BMC counterexample from reset naming that property.  The
structural checks show which port outputs have no combinational path from which
inputs (``valid`` never depends on ``ready``).  The progress proofs bound every wait
of the Framer, the Registers, the stream FIFOs and the DDR history (its input's, with
the memory's readies and responses fair too) when the other side's ``ready`` is fair,
and each has a mutant that stalls for good.  See ``formal/README.md``.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[1] / "formal" / "prove.py"
_spec = importlib.util.spec_from_file_location("tauflow_formal_prove", _PATH)
prove = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = prove
_spec.loader.exec_module(prove)

slow = pytest.mark.slow


def _tail(log: str, n: int = 40) -> str:
    return "\n".join(log.splitlines()[-n:])


def _params(names, slow_names):
    return [pytest.param(n, marks=slow) if n in slow_names else n for n in names]


CORE = {"core_ddr", "core_onchip", "core_default"}


@pytest.mark.parametrize("name", _params(prove.PROOFS, CORE))
def test_proof(name):
    r = prove.run_proof(name)
    assert r.status == "PASS", f"{name}: {r.status}, failed {r.failed}\n{_tail(r.log)}"


@pytest.mark.parametrize("name", _params(["framer", "registers_small", "ddr_history",
                                          "core_ddr", "framer_progress",
                                          "registers_progress", "fifo_progress",
                                          "ddr_history_progress"],
                                         CORE | {"ddr_history_progress"}))
def test_cover(name):
    """Every Cover reached from reset: a beat held through a stall then taken, a
    back-to-back transfer, two writes and two reads answered; for the DDR history a
    whole write burst, a whole read burst and a write response, and the most read
    bursts outstanding that it allows; for the progress proofs each wait one cycle
    short of its bound (the bounds are tight)."""
    r = prove.run_cover(name)
    assert r.status == "PASS", f"{name}: {r.status}\n{_tail(r.log)}"


#: Mutants whose counterexample takes more than ~10 s to find (three write bursts; the
#: DDR history's progress bound passed: about 2.5 min).
SLOW_MUTANTS = {"ddr_writes_ahead", "ddr_stuck"}


@pytest.mark.parametrize("name", _params(prove.MUTANTS,
                                         {k for k in prove.MUTANTS if k.startswith("core")}
                                         | SLOW_MUTANTS))
def test_mutant_caught(name):
    r = prove.run_mutant(name)
    want = prove.MUTANTS[name][1]
    assert r.status == "FAIL", f"mutant {name} not caught: {r.status}\n{_tail(r.log)}"
    assert any(want in f for f in r.failed), f"mutant {name} caught by {r.failed}, " \
                                             f"not by the property '{want}'"


@pytest.mark.parametrize("name", _params(prove.STRUCTURE, CORE))
def test_structure(name):
    r = prove.run_structure(name)
    _, indep, _ = prove.STRUCTURE[name]
    bad = [p for p in indep if not r.independent[p]]
    assert not bad, f"{name}: combinational paths {bad}"


@slow
def test_structure_mutant_caught():
    """m_axis.tvalid made to depend on m_axis.tready: the structural check sees it."""
    r = prove.run_structure("core_valid_on_ready", prove.STRUCTURE_MUTANTS)
    assert not r.independent[("m_axis__tvalid", "m_axis__tready")]


def test_framer_ready_waits_for_valid():
    """For the record: the Framer's ``i.ready`` does depend on ``i.valid`` (and on the
    payload's ``sof`` / ``eol`` and ``o.ready``), which AXI4-Stream allows a receiver."""
    r = prove.run_structure("framer")
    assert not r.independent[("i__ready", "i__valid")]
    assert not r.independent[("i__ready", "o__ready")]
