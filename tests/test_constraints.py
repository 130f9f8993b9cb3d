"""The XDC files agree with the build they constrain."""

import re
from pathlib import Path

from tauflow.rtl.pipeline import BUILDS

ROOT = Path(__file__).resolve().parent.parent / "constraints"


def test_clock_period_is_the_build_target():
    text = (ROOT / "tauflow_core.xdc").read_text()
    periods = [float(p) for p in re.findall(r"^create_clock .*-period ([0-9.]+)", text, re.M)]
    assert periods == [round(1000.0 / BUILDS["default"].clock_mhz, 3)]
    io = re.findall(r"expr \{0\.4 \* ([0-9.]+)\}", text)
    assert [float(v) for v in io] == periods


def test_board_files_present():
    for board in ("zc706.xdc", "kc705.xdc"):
        text = (ROOT / board).read_text()
        assert "tauflow_core.xdc" in text and "Vivado" in text
