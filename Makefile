# tauflow: every target creates the virtual environment from pyproject.toml when missing.
PY_BOOT ?= python3
VENV    := .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
JOBS    ?= 2

export PYTHONHASHSEED := 0

.PHONY: all venv verilog ip formal notebook report report-sweep test regress mutate eval eval-flow eval-ttc eval-ttc-fixed eval-noise bench train calibrate \
        ablate sweep stages clean

all: eval

venv: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PY_BOOT) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e .
	@touch $@

verilog: $(STAMP)
	$(PY) -m tauflow.tools.emit --out build/verilog

ip: $(STAMP)
	$(PY) -m tauflow.tools.ip --out build/ip

report: $(STAMP)
	$(PY) -m tauflow.tools.report --jobs $(JOBS) --out build/report

report-sweep: $(STAMP)
	$(PY) -m tauflow.tools.report sweep --jobs $(JOBS) --out build/report

notebook: $(STAMP)
	$(PY) notebooks/run.py

formal: $(STAMP)
	$(PY) formal/prove.py

test: $(STAMP)
	$(PY) -m pytest -n $(JOBS) -m "not slow" --durations=25 tests

# The tests unmutated first (a killed mutant means something only if its tests pass
# without it), then the mutants, one test process at a time (tools/mutate.py).
regress: $(STAMP)
	$(PY) -m pytest -n $(JOBS) tests
	$(PY) -m tauflow.tools.mutate

mutate: $(STAMP)
	$(PY) -m tauflow.tools.mutate

eval: eval-flow eval-ttc eval-ttc-fixed

eval-flow: $(STAMP)
	$(VENV)/bin/tauflow eval flow --out build/eval

eval-ttc: $(STAMP)
	$(VENV)/bin/tauflow eval ttc --out build/eval

eval-ttc-fixed: $(STAMP)
	$(VENV)/bin/tauflow eval ttc --model fixed --no-baselines --out build/eval/fixed

eval-noise: $(STAMP)
	$(VENV)/bin/tauflow eval ttc --noise 2 4 6 --flicker 0.05 --out build/eval

bench: $(STAMP)
	$(VENV)/bin/tauflow bench
	$(VENV)/bin/tauflow bench --model fixed

train: $(STAMP)
	$(VENV)/bin/tauflow train
	$(VENV)/bin/tauflow calibrate

calibrate: $(STAMP)
	$(VENV)/bin/tauflow calibrate

stages: $(STAMP)
	$(PY) -m tauflow.tools.stages

sweep: $(STAMP)
	$(VENV)/bin/tauflow fixed sweep --out build/fixed

clean:
	rm -rf build

ablate: $(STAMP)
	$(VENV)/bin/tauflow ablate --ttc --out build/eval
