# Two commands do all set-up on a fresh machine: `make sim` and `make test`.
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
SUDO   := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
export ORT_DISABLE_TELEMETRY := 1
export RERUN_ANALYTICS := 0

.PHONY: setup sim test lint bench fixtures mutation jetson-check clean

setup: $(STAMP)

# libusb-1.0-0 is needed at import by open3d and pyrealsense2. torch is pinned to the
# CPU wheel that lies on disk here; a bare `torch` would pull a multi-GB CUDA build.
# The base install is the onboard one (docs/jetson.md); this machine gets every extra.
# constraints.txt pins every other package to the versions the figures in docs/ were
# measured with: a fresh install had moved the held-out results (docs/decisions.md D42).
$(STAMP): pyproject.toml constraints.txt
	@dpkg -s libusb-1.0-0 >/dev/null 2>&1 || { $(SUDO) apt-get update -q && $(SUDO) apt-get install -y -q libusb-1.0-0; }
	@[ -x $(PY) ] || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt torch==2.13.0
	$(PY) -m pip install -q -c constraints.txt -e '.[sim,train,realsense,viz,cluster,dev]'
	@touch $@

sim: setup
	$(VENV)/bin/flightstack sim

lint: setup
	$(VENV)/bin/ruff check .

test: setup lint
	$(VENV)/bin/pytest

bench: setup
	$(VENV)/bin/flightstack bench planner

# Mutation testing of the core onboard modules against their own tests (minutes; not part of `make test`):
# runs/mutation/report.md. mutmut (the `mutation` extra) is installed here only, not by setup.
mutation: setup
	$(PY) -m pip install -q -c constraints.txt -e '.[mutation]'
	$(PY) scripts/mutation.py

# Re-record the flight recordings the replay tests check (tests/data/README.md).
fixtures: setup
	$(PY) scripts/record_fixtures.py

# Does the onboard install resolve on the Jetson (JetPack 6: CPython 3.10, aarch64, glibc 2.35), binaries
# only? Asks PyPI; not part of `make test`. pip judges environment markers by the machine it runs on, not by
# --platform, so the script writes the base requirements with the markers evaluated for the Jetson, then checks
# that constraints-onboard.txt pins every package the resolver chose.
JETSON_PY   ?= $(if $(wildcard $(PY)),$(PY),python3)
JETSON_TAGS := $(foreach v,35 34 33 32 31 30 29 28 27 26 25 24 23 22 21 20 19 18 17,manylinux_2_$(v)_aarch64) \
               manylinux2014_aarch64 linux_aarch64
jetson-check:
	@mkdir -p runs
	$(JETSON_PY) scripts/onboard_requirements.py --extra realsense > runs/onboard-requirements.txt
	$(JETSON_PY) -m pip install --dry-run --ignore-installed --only-binary=:all: \
	  --python-version 3.10 --implementation cp --abi cp310 $(addprefix --platform ,$(JETSON_TAGS)) \
	  -c constraints-onboard.txt -r runs/onboard-requirements.txt --report runs/jetson-report.json
	$(JETSON_PY) scripts/onboard_requirements.py --check-pinned runs/jetson-report.json

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
