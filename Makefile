# tbmpc — make demo | test | test-fast | bench | clean | install | data
#
#   make demo   the whole pipeline on the sample logs of data/ through `tbmpc run` into build/demo
#               (only the stages whose inputs changed run again), then prints where the report is
#   make test   the test suite (the command CI runs)
#   make test-fast  the tests not marked slow (@pytest.mark.slow: the wheel in a fresh venv, whole runs)
#   make bench  every benchmark of benchmarks/ (prints figures and the machine)
#   make clean  remove build outputs
# `demo`, `test`, `test-fast` and `bench` create .venv (make install) when it is missing.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
TBMPC  := $(BIN)/tbmpc

CONFIG ?= pipelines/ardrone2.yaml
BUILD  ?= build/demo

.PHONY: install demo test test-fast bench clean data

install: $(STAMP)

# Create .venv when it is missing and install the package with its test extras.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile tests

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m "not slow" tests

bench: $(STAMP)
	@for b in benchmarks/*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf build .pytest_cache .hypothesis

# --------------------------------------------------------------------------- the demo

# one orchestrator: tbmpc run reads every parameter (logs, validation seed and duration, jobs) from
# the config and skips the stages whose inputs did not change
demo: $(STAMP)
	$(TBMPC) run $(CONFIG) --build $(BUILD)
	@echo "report: $(BUILD)/report.md (self-contained HTML: $(BUILD)/report.html)"

# --------------------------------------------------------------------------- sample data

# The sample identification logs of data/ (provenance: data/README.md). Deterministic per seed.
DATA_SIM := $(TBMPC) -q simulate --config $(CONFIG) --scenario identification
data: $(STAMP)
	$(DATA_SIM) --seed 1 --duration 90 --out data/ident-seed1.mcap
	$(DATA_SIM) --seed 2 --duration 90 --out data/ident-seed2.mcap
	$(DATA_SIM) --seed 3 --duration 60 --yaw 0.5 --out data/ident-seed3-yaw0.5.mcap
