# The two commands a new user needs: `make run` and `make test`.
# Both create .venv and install the project on first use.
#
# ROS 2 Jazzy comes from one of two places, and make says which:
# - a sourced /opt/ros/jazzy (Ubuntu 24.04, apt, Python 3.12): the venv is made with that
#   Python and --system-site-packages, so it sees rclpy and the message packages, and the
#   ros-jazzy-* wheels are left out;
# - otherwise the ros-jazzy-* wheels from PyPI (the ros-wheels extra), cp311 builds: Python 3.11.
# A venv made for the other one is made again.
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
ifeq ($(ROS_DISTRO),jazzy)
ROS_FROM := the sourced ROS 2 Jazzy (ROS_DISTRO=jazzy; its Python 3.12 and packages)
ROS_KIND := system
PYTHON ?= /usr/bin/python3
VENV_FLAGS := --system-site-packages
EXTRAS := dev
else
ROS_FROM := the ros-jazzy-* wheels from PyPI (cp311 builds)
ROS_KIND := wheels
PYTHON ?= $(shell command -v python3.11 || echo python3)
VENV_FLAGS :=
EXTRAS := dev,ros-wheels
endif

.PHONY: run test bench results clean ros-source sample-bag FORCE

ros-source: $(STAMP)
	@echo "kneesim: ROS 2 from $(ROS_FROM); $$($(BIN)/python --version)"

# The stamp holds which ROS the venv was made for; a venv for the other one is made again.
$(STAMP): pyproject.toml $(if $(filter-out $(ROS_KIND),$(shell cat $(STAMP) 2>/dev/null)),FORCE)
	@echo "kneesim: installing for ROS 2 from $(ROS_FROM)"
	@if [ -s $(STAMP) ] && [ "$$(cat $(STAMP))" != "$(ROS_KIND)" ]; then rm -rf $(VENV); fi
	$(PYTHON) -m venv $(VENV_FLAGS) $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[$(EXTRAS)]'
	echo $(ROS_KIND) > $(STAMP)

# The node graph on the default virtual subject: a tuning trial to success or the
# 135-update cap, recorded to a rosbag2 MCAP bag under bags/. Shorter: make run ARGS="--updates 10".
ARGS ?=
run: $(STAMP) ros-source
	$(BIN)/kneesim launch --subject AB1 --task treadmill --mode lockstep --bag-dir bags $(ARGS)

test: $(STAMP) ros-source
	$(BIN)/ruff check src tests benchmarks ros_ws/src
	# The in-process tests on every core, then the ROS-graph tests alone: their real-time
	# deadlines are wall-clock (tests/conftest.py names them). Both parts always run.
	$(BIN)/python -m pytest -q -m "not ros_graph" -n auto --dist loadfile; in_process=$$?; \
	$(BIN)/python -m pytest -q -m ros_graph; ros_graph=$$?; \
	test $$in_process -eq 0 && test $$ros_graph -eq 0

# bags/sample: 9 s of sim time of the default graph (8 strides, the first update computed;
# about 4.5 MiB), to open at once: kneesim bag info|plot, Foxglove with docs/foxglove/kneesim_layout.json.
sample-bag: $(STAMP) ros-source
	rm -rf bags/sample bags/.sample
	$(BIN)/kneesim launch --subject AB1 --task treadmill --mode lockstep --seconds 9 --bag-dir bags/.sample
	mv bags/.sample/kneesim_AB1_* bags/sample && rmdir bags/.sample
	$(BIN)/kneesim bag info bags/sample

# The quick benchmarks (a few minutes); the README lists the long ones.
bench: $(STAMP)
	$(BIN)/python benchmarks/plant_rtf.py
	$(BIN)/python benchmarks/controller_cost.py
	$(BIN)/python benchmarks/pice_offline.py

# The seed's experiments at their default sizes (hours on two cores): docs/results/, its
# summary.json, docs/results.md and the README's status block. WORKERS=N runs trials in parallel.
# Then docs/drl's tables and figures, from the shipped models, where the environment's or the
# agents' code changed since they were evaluated. Each part redoes only what is out of date.
WORKERS ?= 1
DRL_MODELS := $(wildcard docs/drl/models/*)
results: $(STAMP)
	$(BIN)/kneesim experiment all --out docs/results --workers $(WORKERS) --readme README.md --stale-only
	$(BIN)/kneesim drl check --out docs/drl || $(BIN)/kneesim drl eval $(DRL_MODELS) --episodes 50 --out docs/drl

clean:
	rm -rf $(VENV) out build *.egg-info
