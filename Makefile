# tdc-hil: everything a fresh machine with python3 and make needs.
#   make run              create .venv, install, run the section 4 comparison (PID, AFC, TDCIVF)
#   make test             create .venv with the test extra; lint, type check, then the whole suite
#   make native           build the lockstep tick's modules with mypyc (build/mypyc/; pure Python without a C compiler)
#   make test-socketcan   run the SocketCAN-marked tests on a real vcan0 (native, or in a qemu VM)
#   make lint             ruff on everything; mypy (strict) on the SocketCAN VM runner
#   make try-virtme-ng    reproduce the evaluation of virtme-ng as the VM runner (scripts/socketcan_vm/NOTES.md)
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run test test-socketcan try-virtme-ng bench lint native dbc eds clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# The compiled hot path (tdc_hil/host/native.py): rebuilt when a source it was built from changed,
# else a check of the manifest's hashes (a fraction of a second).
native: $(STAMP)
	$(PY) scripts/build_native.py

run: $(STAMP) native
	$(VENV)/bin/tdc-hil run --experiment configs/experiments/paper_s4.yaml --controller pid,afc,tdcivf

# The suite runs inside a private network namespace (loopback + a multicast route), so the
# two-process tests over udp_multicast never put multicast on the host's network.
test: $(STAMP) lint native
	$(VENV)/bin/tdc-hil netns -- $(PY) -m pytest -q

# scripts/socketcan_runner.py is the entry point of the runner package scripts/socketcan_vm/.
test-socketcan: $(STAMP) native
	$(PYTHON) scripts/socketcan_runner.py --venv $(VENV) --timeout 1800 -- -m socketcan -q -rA tests

try-virtme-ng: $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,virtme]'
	sh scripts/try_virtme_ng.sh $(VENV)

bench: $(STAMP) native
	$(VENV)/bin/tdc-hil netns -- $(PY) -m benchmarks

lint: $(STAMP)
	$(VENV)/bin/ruff check tdc_hil firmware_sim tests benchmarks scripts examples
	$(VENV)/bin/mypy

dbc: $(STAMP)
	$(VENV)/bin/tdc-hil dbc -o configs/tdc_hil.dbc

eds: $(STAMP)
	$(PY) -m tdc_hil.wire.canopen.eds configs

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
