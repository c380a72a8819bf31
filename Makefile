# Two commands: `make demo` and `make test`. Both set up .venv first.
# `make test-fast` runs the tests that start no ROS process (not marked `ros`); a tripwire
# (tests/tripwire) fails any process of that run that initialises a ROS context and lists it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-fast bench clean

setup: $(STAMP)

$(STAMP): requirements.txt constraints.txt pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -r requirements.txt -c constraints.txt
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

demo: $(STAMP)
	$(BIN)/exo paper --out results/paper

test: $(STAMP)
	$(BIN)/python -m pytest -q

TRIPWIRE := $(abspath $(VENV)/ros-tripwire.log)
test-fast: $(STAMP)
	rm -f $(TRIPWIRE)
	EXO_ROS_TRIPWIRE=$(TRIPWIRE) PYTHONPATH=$(abspath tests/tripwire) \
	    $(BIN)/python -m pytest -q -m "not ros"; status=$$?; \
	if [ -s $(TRIPWIRE) ]; then echo "ROS started in make test-fast:"; cat $(TRIPWIRE); exit 1; fi; \
	exit $$status

bench: $(STAMP)
	$(BIN)/exo bench --out results/bench.json

clean:
	rm -rf $(VENV) results build src/*.egg-info
