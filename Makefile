# Set-up and the two entry points of the README: `make demo` and `make test`.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test sweep worlds planners horizons fleet sensitivity bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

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

sensitivity: $(STAMP)
	$(BIN)/rover-ipp sensitivity --seeds 20 --workers 2 --out results/sensitivity
	$(BIN)/rover-ipp plot results/sensitivity

bench: $(STAMP)
	$(BIN)/rover-ipp bench --out results/bench.json

clean:
	rm -rf $(VENV) build *.egg-info results
