# tbmpc — make install | demo | test | bench | clean
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
BUILD  ?= build/demo

.PHONY: install demo test bench clean data

install: $(STAMP)

# Create .venv when it is missing and install the package with its test extras.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 tests

# The sample identification logs of data/ (provenance: data/README.md). Deterministic per seed.
DATA_SIM := $(BIN)/tbmpc -q simulate --config pipelines/ardrone2.yaml --scenario identification
data: $(STAMP)
	$(DATA_SIM) --seed 1 --duration 90 --out data/ident-seed1.mcap
	$(DATA_SIM) --seed 2 --duration 90 --out data/ident-seed2.mcap
	$(DATA_SIM) --seed 3 --duration 60 --yaw 0.5 --out data/ident-seed3-yaw0.5.mcap

bench: $(STAMP)
	@for b in benchmarks/*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf build .pytest_cache .hypothesis
