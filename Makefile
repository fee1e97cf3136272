# Two commands set everything up on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
OUT    ?= runs/default

.PHONY: install run sim test test-fast lint bench faults certs clean

install: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

# The default scenario, for real: one world process and one OS process per class-A agent.
run: install
	$(VENV)/bin/zfleet run --out $(OUT)

# The same scenario in one process (fast, deterministic).
sim: install
	$(VENV)/bin/zfleet sim --out runs/sim

test: install
	$(PY) -m pytest -q

test-fast: install
	$(PY) -m pytest -q -m "not slow"

lint: install
	$(VENV)/bin/ruff check .

bench: install
	$(PY) -m bench

clean:
	rm -rf runs .pytest_cache
