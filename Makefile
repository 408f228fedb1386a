# Every target creates .venv on first use (idempotent: a stamp file records the installed
# pyproject.toml, so nothing is reinstalled unless it changed).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv test test-fast train bench bench-quick clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# torch first, from the local CPU wheel; the project's range then installs nothing more.
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

test: venv
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy src
	$(BIN)/python -m pytest -q

test-fast: venv
	$(BIN)/python -m pytest -q -m "not slow"

DEMO_ROOT := runs/demo
DEMO_RUN := $(DEMO_ROOT)/cacc_catchup/imagcomm/seed0

# ImagComm on CACC Catch-up with the tuned preset (a few minutes on 2 cores), then the same 50
# held-out episodes for the trained policy, the best constant level (ovm_3), the keep-the-speed
# controller (ovm_0) and the linear controller (constant gains inside the hull of the four
# levels, tuned on the 50 validation episodes: well under a minute)
train: venv
	$(BIN)/netmarl train --scenario cacc_catchup --algo imagcomm --preset tuned --steps 300000 --run-dir $(DEMO_RUN)
	$(BIN)/netmarl evaluate --controller ovm_0 --scenario cacc_catchup --root $(DEMO_ROOT)
	$(BIN)/netmarl evaluate --controller ovm_3 --scenario cacc_catchup --root $(DEMO_ROOT)
	$(BIN)/netmarl tune-linear --scenario cacc_catchup --hull --root $(DEMO_ROOT)
	$(BIN)/netmarl evaluate --controller linear --scenario cacc_catchup --root $(DEMO_ROOT)
	$(BIN)/netmarl evaluate $(DEMO_RUN)
	@echo "Results: $(DEMO_RUN)/ (config.yaml, train.csv, tb/, checkpoints/, eval/summary.json); higher (less negative) is better"

# a few minutes; writes benchmarks/results/quick/ (its own BENCHMARKS.md), not the full results
bench-quick: venv
	$(BIN)/python benchmarks/bench.py suite --quick

# about two hours, the machine otherwise idle; rewrites benchmarks/results/ and BENCHMARKS.md
bench: venv
	$(BIN)/python benchmarks/bench.py suite

clean:
	rm -rf $(VENV) build src/*.egg-info
