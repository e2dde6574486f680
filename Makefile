# The two commands of the README. Both bootstrap .venv on a fresh machine.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: sitl test bench experiments bytecode clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# Where PYTHONDONTWRITEBYTECODE is set (as on the machines CI runs on) Python caches no
# bytecode, so every vehicle process compiled the project's sources again at its start
# (≈ 0.15 s each, hundreds of starts in the suite). compileall writes the cache explicitly,
# and only for files changed since it last ran.
bytecode: $(STAMP)
	@$(BIN)/python -m compileall -q -j 0 autopilot simulator quadsitl quadsitl_app gcs_scripts bench tests

sitl: bytecode
	$(BIN)/quadsitl run $(ARGS)

# First a line saying how fast this host is (bench/host_line.py: hosts of one kind differ
# several-fold), then ruff ([tool.ruff] in pyproject.toml: a lint finding fails the target in
# a second, before minutes of flights), then the suite on every core, a test file to a worker
# (pytest-xdist): many tests wait on wall time, and vehicles lease their ports, so workers
# never share one. PYTEST_WORKERS=0 runs it in one process.
PYTEST_WORKERS ?= auto

test: bytecode
	@$(BIN)/python bench/host_line.py
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -n $(PYTEST_WORKERS) --dist loadfile --no-loadscope-reorder $(PYTEST_ARGS)

# The source papers' experiments as SITL flights: experiments_out/report.md and its PNGs.
# EXPERIMENTS_ARGS=--quick for the short version, --only nmpc_vs_pid for one paper.
experiments: bytecode
	$(BIN)/python -m gcs_scripts.experiments --out experiments_out $(EXPERIMENTS_ARGS)

# Every figure of issue #11 in one table (bench/suite.py); BENCH_ARGS=--quick for a smoke run,
# BENCH_ARGS="--json OUT" to keep the rows.
bench: bytecode
	$(BIN)/python bench/suite.py $(BENCH_ARGS)

clean:
	rm -rf $(VENV) build *.egg-info
