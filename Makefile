# Set-up and the two entry points of the README: `make demo` and `make test`.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test sweep worlds planners horizons fleet energy sensitivity benchmark bench docs lock clean

# The set-up installs the exact versions of requirements.lock (the dependencies and the test
# extra), then rover-ipp itself without resolving anything more; redone when the lock or
# pyproject.toml changes.
$(STAMP): requirements.lock pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -r requirements.lock
	$(BIN)/pip install --quiet --no-deps -e .
	touch $(STAMP)

# Refresh requirements.lock from pyproject.toml's ranges and its test extra, for $(PYTHON), with
# pip-tools in a throwaway venv (pins already in the lock are kept where the ranges allow them;
# `make lock LOCK_FLAGS=--upgrade` takes the newest releases instead).
LOCK_FLAGS ?=
lock:
	tools=$$(mktemp -d) && trap 'rm -rf "$$tools"' EXIT && \
	$(PYTHON) -m venv "$$tools" && \
	"$$tools/bin/pip" install --quiet pip-tools && \
	CUSTOM_COMPILE_COMMAND="make lock" "$$tools/bin/pip-compile" --quiet --extra test --strip-extras \
		--no-emit-index-url --no-emit-find-links $(LOCK_FLAGS) --output-file requirements.lock pyproject.toml

demo: $(STAMP)
	$(BIN)/rover-ipp demo --out results/demo

test: $(STAMP)
	$(BIN)/python -m pytest -n 2 -q

sweep: $(STAMP)
	$(BIN)/rover-ipp sweep --config comparison --workers 2
	$(BIN)/rover-ipp plot results/sweep

worlds: $(STAMP)
	$(BIN)/rover-ipp sweep --config worlds --workers 2
	$(BIN)/rover-ipp plot results/worlds

planners: $(STAMP)
	$(BIN)/rover-ipp sweep --config planners --workers 2
	$(BIN)/rover-ipp plot results/planners
	$(BIN)/rover-ipp compare-planners --objectives aefe,efe --seeds 5 --out results/compare

horizons: $(STAMP)
	$(BIN)/rover-ipp horizons --seeds 20 --workers 2 --out results/horizons

fleet: $(STAMP)
	$(BIN)/rover-ipp fleet --seeds 20 --workers 2 --out results/fleet
	$(BIN)/rover-ipp fleet --world mujoco --seeds 20 --workers 2 --out results/fleet-mujoco

energy: $(STAMP)
	$(BIN)/rover-ipp energy --seeds 20 --mujoco-seeds 10 --workers 2 --out results/energy

sensitivity: $(STAMP)
	$(BIN)/rover-ipp sensitivity --seeds 20 --workers 2 --out results/sensitivity
	$(BIN)/rover-ipp plot results/sensitivity

# The field-suite benchmark: the 7 methods on the suite's 20 test fields x 5 seeds, aEFE and EFE
# tuned on its 20 train fields, and teams (docs/benchmark.md is its report).
benchmark: $(STAMP)
	$(BIN)/rover-ipp benchmark --workers 2 --out results/benchmark

bench: $(STAMP)
	$(BIN)/rover-ipp bench --out results/bench.json

# The settings reference, from the settings' one declaration (tests/test_docs.py fails when stale).
docs: $(STAMP)
	$(BIN)/python -c "from evaluation.cli import settings_reference; open('docs/settings.md', 'w').write(settings_reference())"

clean:
	rm -rf $(VENV) build *.egg-info results
