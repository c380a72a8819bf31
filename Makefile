# Two commands: `make demo` and `make test`. Both set up .venv first.
# `make test` runs every module's tests but the ones marked `slow` (full matrices, long
# scenarios), which `make test-slow` runs; .ci/run runs both.
# `make test-fast` runs the tests that start no ROS process and run no whole command, study
# or install end to end (not marked `ros`, `slow` or `e2e`), in two
# pytest-xdist workers, with 100 examples per safety-invariant machine (2000 in make test);
# a tripwire (tests/tripwire) fails any process of that run that initialises a ROS context and lists it.
# `make colcon` builds the project as the ROS 2 package exo_adrc with colcon (from PyPI) in
# build/colcon/ and checks its installed executables (tools/colcon.sh).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-fast test-slow test-stress mutation bench colcon clean

setup: $(STAMP)

$(STAMP): requirements.txt constraints.txt pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -r requirements.txt -c constraints.txt
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

demo: $(STAMP)
	$(BIN)/exo paper --out results/paper

test: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

TRIPWIRE := $(abspath $(VENV)/ros-tripwire.log)
test-fast: $(STAMP)
	rm -f $(TRIPWIRE)
	EXO_ROS_TRIPWIRE=$(TRIPWIRE) PYTHONPATH=$(abspath tests/tripwire) EXO_INVARIANT_EXAMPLES=100 \
	    $(BIN)/python -m pytest -q -m "not ros and not slow and not e2e" -n 2; status=$$?; \
	if [ -s $(TRIPWIRE) ]; then echo "ROS started in make test-fast:"; cat $(TRIPWIRE); exit 1; fi; \
	exit $$status

# `make test` on a fresh clone of HEAD with two CPU-bound processes beside it (which it
# starts and stops), RUNS runs in a row (default 3), stopping at the first failure.
RUNS ?= 3
test-stress:
	RUNS=$(RUNS) bash tools/test-stress.sh

# Mutation testing of the modules in pyproject.toml [tool.mutmut] only_mutate, against the
# fast tests it names; a fresh run each time. MUTANTS narrows it (e.g. MUTANTS='exo_plant.model.*'),
# JOBS is the number of worker processes. Prints the survivors, then the score per module.
MUTANTS ?=
JOBS ?= 2
mutation: $(STAMP)
	rm -rf mutants && mkdir mutants
	$(BIN)/mutmut run --max-children $(JOBS) $(MUTANTS) > mutants/run.log 2>&1 \
	    || { tail -20 mutants/run.log; exit 1; }
	$(BIN)/mutmut results
	$(BIN)/mutmut results --all true | awk '{ split($$1, name, "."); module = name[1] "." name[2]; \
	    total[module]++; if ($$2 == "killed" || $$2 == "timeout") killed[module]++ } \
	    END { for (m in total) printf "%-26s %4d of %4d mutants killed (%5.1f%%)\n", m, \
	          killed[m], total[m], 100 * killed[m] / total[m] }' | sort

bench: $(STAMP)
	$(BIN)/exo bench --out results/bench.json

colcon: $(STAMP)
	BIN=$(abspath $(BIN)) bash tools/colcon.sh

clean:
	rm -rf $(VENV) results build src/*.egg-info mutants
