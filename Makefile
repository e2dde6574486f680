# The two commands of the README. Both bootstrap .venv on a fresh machine.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: sitl test bench experiments clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

sitl: $(STAMP)
	$(BIN)/quadsitl run $(ARGS)

test: $(STAMP)
	$(BIN)/python -m pytest $(PYTEST_ARGS)

# The seeds' experiments as SITL flights: experiments_out/report.md and its PNGs.
# EXPERIMENTS_ARGS=--quick for the short version, --only seed002 for one seed.
experiments: $(STAMP)
	$(BIN)/python -m gcs_scripts.experiments --out experiments_out $(EXPERIMENTS_ARGS)

# Every figure of issue #11 in one table (bench/suite.py); BENCH_ARGS=--quick for a smoke run,
# BENCH_ARGS="--json OUT" to keep the rows.
bench: $(STAMP)
	$(BIN)/python bench/suite.py $(BENCH_ARGS)

clean:
	rm -rf $(VENV) build *.egg-info
