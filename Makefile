# The two commands a new user needs: `make run` and `make test`.
# Both create .venv and install the project on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test bench results clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The node graph on the default virtual subject: a tuning trial to success or the
# 135-update cap, recorded to a rosbag2 MCAP bag under bags/. Shorter: make run ARGS="--updates 10".
ARGS ?=
run: $(STAMP)
	$(BIN)/kneesim launch --subject AB1 --task treadmill --mode lockstep --bag-dir bags $(ARGS)

test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks ros_ws/src
	$(BIN)/python -m pytest -q

# The quick benchmarks (a few minutes); the README lists the long ones.
bench: $(STAMP)
	$(BIN)/python benchmarks/plant_rtf.py
	$(BIN)/python benchmarks/controller_cost.py
	$(BIN)/python benchmarks/pice_offline.py

# The seed's experiments at their default sizes (hours on two cores): docs/results/, its
# summary.json, docs/results.md and the README's status block. WORKERS=N runs trials in parallel.
WORKERS ?= 1
results: $(STAMP)
	$(BIN)/kneesim experiment all --out docs/results --workers $(WORKERS) --readme README.md

clean:
	rm -rf $(VENV) out build *.egg-info
