# tbmpc — make demo | test | bench | clean | install | run | data
#
#   make demo   the whole pipeline on the sample logs of data/ (stage targets below, chained on
#               their artifacts: only what is out of date is rebuilt), then prints where the report is
#   make test   the test suite (the command CI runs)
#   make bench  every benchmark of benchmarks/ (prints figures and the machine)
#   make run    the same pipeline through `tbmpc run` (its own stage cache) into build/ardrone2
#   make clean  remove build outputs
# `demo`, `test`, `bench` and `run` create .venv (make install) when it is missing.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
TBMPC  := $(BIN)/tbmpc

CONFIG ?= pipelines/ardrone2.yaml
BUILD  ?= build/demo
LOGS   := $(sort $(wildcard data/*.mcap))
# the validation flight flown with the controller (as run.validation in the config)
VALIDATION_SEED     ?= 7
VALIDATION_DURATION ?= 60

.PHONY: install demo test bench run clean data

install: $(STAMP)

# Create .venv when it is missing and install the package with its test extras.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile tests

bench: $(STAMP)
	@for b in benchmarks/*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

run: $(STAMP)
	$(TBMPC) run $(CONFIG) --build build/ardrone2

clean:
	rm -rf build .pytest_cache .hypothesis

# --------------------------------------------------------------------------- the demo, stage by stage

demo: $(BUILD)/report.md
	@echo "report: $(BUILD)/report.md (self-contained HTML: $(BUILD)/report.html)"

$(BUILD)/dataset.npz: $(LOGS) $(CONFIG) | $(STAMP)
	@mkdir -p $(BUILD)
	$(TBMPC) ingest $(LOGS) --config $(CONFIG) --out $@

$(BUILD)/sweep.json $(BUILD)/model.json &: $(BUILD)/dataset.npz $(CONFIG)
	$(TBMPC) sweep-alpha-beta $< --config $(CONFIG) --out $(BUILD)/sweep.json --model-out $(BUILD)/model.json \
	    --plot $(BUILD)/heatmap.png --jobs 2

$(BUILD)/disturbance.json: $(BUILD)/dataset.npz $(BUILD)/model.json $(CONFIG)
	$(TBMPC) hull $< --model $(BUILD)/model.json --config $(CONFIG) --out $@

$(BUILD)/sets.json: $(BUILD)/model.json $(BUILD)/disturbance.json $(CONFIG)
	$(TBMPC) sets --model $(BUILD)/model.json --disturbance $(BUILD)/disturbance.json --config $(CONFIG) --out $@

$(BUILD)/controller.json: $(BUILD)/sets.json $(CONFIG)
	$(TBMPC) export --sets $< --config $(CONFIG) --out $@ --c-code $(BUILD)/c

$(BUILD)/validation.mcap: $(BUILD)/controller.json $(CONFIG)
	$(TBMPC) simulate --config $(CONFIG) --scenario validation --controller $< \
	    --seed $(VALIDATION_SEED) --duration $(VALIDATION_DURATION) --out $@

$(BUILD)/replay.json: $(BUILD)/validation.mcap $(BUILD)/controller.json $(CONFIG)
	$(TBMPC) replay $< --controller $(BUILD)/controller.json --config $(CONFIG) --out $@ --figures $(BUILD)/figures

$(BUILD)/report.md: $(BUILD)/replay.json $(BUILD)/sweep.json $(BUILD)/sets.json
	$(TBMPC) report $(BUILD) --out $@

# --------------------------------------------------------------------------- sample data

# The sample identification logs of data/ (provenance: data/README.md). Deterministic per seed.
DATA_SIM := $(TBMPC) -q simulate --config $(CONFIG) --scenario identification
data: $(STAMP)
	$(DATA_SIM) --seed 1 --duration 90 --out data/ident-seed1.mcap
	$(DATA_SIM) --seed 2 --duration 90 --out data/ident-seed2.mcap
	$(DATA_SIM) --seed 3 --duration 60 --yaw 0.5 --out data/ident-seed3-yaw0.5.mcap
