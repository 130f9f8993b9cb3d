# tauflow: every target creates the virtual environment from pyproject.toml when missing.
PY_BOOT ?= python3
VENV    := .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
JOBS    ?= 2

export PYTHONHASHSEED := 0

.PHONY: all venv test regress eval eval-flow eval-ttc bench train ablate clean

all: eval

venv: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PY_BOOT) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e .
	@touch $@

test: $(STAMP)
	$(PY) -m pytest -n $(JOBS) -m "not slow" tests

regress: $(STAMP)
	$(PY) -m pytest -n $(JOBS) tests

eval: eval-flow eval-ttc

eval-flow: $(STAMP)
	$(VENV)/bin/tauflow eval flow --out build/eval

eval-ttc: $(STAMP)
	$(VENV)/bin/tauflow eval ttc --out build/eval

bench: $(STAMP)
	$(VENV)/bin/tauflow bench

train: $(STAMP)
	$(VENV)/bin/tauflow train

clean:
	rm -rf build

ablate: $(STAMP)
	$(VENV)/bin/tauflow ablate --out build/eval
