# Two commands set everything up on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
OUT    ?= runs/default
ARGS   ?=

.PHONY: install run sim test test-fast lint bench faults certs netns-deps clean

install: $(STAMP)

# (setup.py builds protocol._fast: a changed C source is rebuilt by the next make)
$(STAMP): pyproject.toml setup.py protocol/_fast.c
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

# The default scenario, for real: one world process and one OS process per class-A agent.
run: install
	$(VENV)/bin/zfleet run --out $(OUT) $(ARGS)

# The same scenario in one process (fast, deterministic).
sim: install
	$(VENV)/bin/zfleet sim --out runs/sim

# tests/unit is pure computation: it runs on $(JOBS) workers at idle priority beside the
# rest, which starts real processes and Zenoh sessions on the wall clock and leaves most
# of the CPU idle (tests/suite.sh says why this does not load the real-time tests).
JOBS ?= 2
test: install netns-deps
	@tests/suite.sh $(PY) $(JOBS)

test-fast: install
	$(PY) -m pytest -q -m "not slow"

lint: install
	$(VENV)/bin/ruff check .

bench: install
	$(PY) -m bench

# The fault-injection sweep: a table and a heat-map in docs/reliability.md.
faults: install
	$(PY) -m bench.faults

# Certificates for the secure profile's tests (a throw-away CA, never committed).
certs: install
	$(PY) -m deploy.secure.certs --out deploy/certs

# The multi-host tests build network namespaces and impair links with nftables.
netns-deps:
	@command -v nft >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    (apt-get update -qq && apt-get install -y -qq nftables iproute2 >/dev/null) \
	      || echo "netns-deps: could not install nftables; netns tests will say why they skip"; \
	  else echo "netns-deps: not root or no apt-get; netns tests will say why they skip"; fi; }

clean:
	rm -rf runs .pytest_cache
