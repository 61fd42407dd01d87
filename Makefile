# Workspace entry points. `make demo` and `make test` are the two a newcomer needs.
SHELL := /bin/bash
PY ?= python3
VENV := .venv
STAMPS := .stamps
ROS_SYSTEM := $(wildcard /opt/ros/jazzy/setup.bash)
SRC_FILES := $(shell find src -type f -not -path '*/__pycache__/*' 2>/dev/null)

.PHONY: all venv build demo demo-live test lint typecheck unit integration clean distclean model calibrate bench bench-perf bench-reliability

all: build

# The virtual environment: pinned Python dependencies (and the ROS 2 wheels unless a
# system ROS 2 Jazzy exists, whose packages the venv then sees).
$(STAMPS)/venv: requirements.txt requirements-ros.txt constraints.txt
	@mkdir -p $(STAMPS)
	@$(PY) -c 'import ensurepip' 2>/dev/null || { command -v apt-get >/dev/null && \
	  echo "installing python3-venv (Debian)" && apt-get update -qq && \
	  apt-get install -y -qq python3-venv >/dev/null; }
ifeq ($(ROS_SYSTEM),)
	$(PY) -m venv $(VENV)
	$(VENV)/bin/pip install --disable-pip-version-check -q -c constraints.txt -r requirements.txt -r requirements-ros.txt
else
	$(PY) -m venv --system-site-packages $(VENV)
	$(VENV)/bin/pip install --disable-pip-version-check -q -c constraints.txt -r requirements.txt
endif
	@touch $@

venv: $(STAMPS)/venv

# colcon build, redone only when a file under src/ changed.
$(STAMPS)/build: $(STAMPS)/venv $(SRC_FILES) colcon.meta
	@set +u; [ -z "$(ROS_SYSTEM)" ] || source $(ROS_SYSTEM); source $(VENV)/bin/activate; \
	  colcon --log-base log build --symlink-install --base-paths src --event-handlers console_direct- > log/colcon-build.txt 2>&1 \
	  || { cat log/colcon-build.txt; exit 1; }
	@# numba compiles the kernels once into build/numba_cache; nodes then load them all
	@# before they spin. Most compile at their first call, so short batch runs through
	@# every law and observer (faults included) call each once here; otherwise the
	@# first graph run compiled them inside its loop (0.6 s without a command).
	./env.sh python -c "import sinus_robot_sim.plant_kernel, sinus_fdi_observer.kernels, sinus_ftc_controller.law_kernels"
	@rm -rf build/warmup
	@for run in adaptive:ts_rflo oflc:rflo flc:flo flc:gmo; do \
	  ./env.sh python -m sinus_bringup.batch --scenario actuator_sensor --duration 1.3 \
	    --controller $${run%%:*} --observer $${run##*:} --out build/warmup/$${run%%:*}_$${run##*:} \
	    > build/warmup.log 2>&1 || { cat build/warmup.log; exit 1; }; \
	done
	@touch $@

build: log $(STAMPS)/build
log:
	@mkdir -p log

demo: build
	./env.sh python -m sinus_bringup.demo

# The demo watched live: connect the Foxglove app to ws://localhost:8765 (LIVE_PORT=...)
# and open src/sinus_bringup/config/foxglove/sinus_teleop_layout.json.
LIVE_PORT ?= 8765
demo-live: build
	./env.sh python -m sinus_bringup.demo --live $(LIVE_PORT)

# The shipped identified model (sinus_fdi_observer/config/model.yaml): healthy runs with
# a torque dither (the multi-sine and the sinus-access manoeuvre, seed 0, train and
# validate; the multi-sine on seed 1, a plant with other perturbed parameters, is scored
# only), then the identification. The runs use the momentum observer, which needs no
# identified model, so this works without one. About 6 minutes.
MODEL_RUNS := bags/model
MODEL_FILE := src/sinus_fdi_observer/config/model.yaml
model: build
	rm -rf $(MODEL_RUNS)/multisine_seed0 $(MODEL_RUNS)/multisine_seed1 $(MODEL_RUNS)/access_seed0
	./env.sh python -m sinus_bringup.scenario --scenario multisine --controller flc \
	  --observer gmo --seed 0 --out $(MODEL_RUNS)/multisine_seed0 --quiet
	./env.sh python -m sinus_bringup.scenario --scenario identification_access --controller flc \
	  --observer gmo --seed 0 --out $(MODEL_RUNS)/access_seed0 --quiet
	./env.sh python -m sinus_bringup.scenario --scenario multisine --controller flc \
	  --observer gmo --seed 1 --out $(MODEL_RUNS)/multisine_seed1 --quiet
	./env.sh python -m sinus_fdi_observer.identify $(MODEL_RUNS)/multisine_seed0/bag \
	  $(MODEL_RUNS)/access_seed0/bag --evaluate $(MODEL_RUNS)/multisine_seed1/bag --out $(MODEL_FILE)

# The benchmarks (lock-step, 10 seeds): fault detection and identification, then the
# paper's Fig. 24 comparison of the controllers. Runs already in bags/bench are reused.
bench: build
	./env.sh python -m sinus_bringup.benchmark fdi --out bags/bench/fdi
	./env.sh python -m sinus_bringup.benchmark ftc --out bags/bench/ftc

# Speed (issues 6, 14): the five-process DDS ring floor; per process layout the graph in
# lock-step, in real time at 500 Hz and 1 kHz, and the real-time FTC check; the cores' and
# the plant's step cost, the fuzzy engine against scikit-fuzzy, the batch matrix. About
# 15 minutes; the figures depend on the machine's load (perf.json records it).
bench-perf: build
	./env.sh python -m sinus_bringup.benchmark perf --out bags/bench/perf

# Safety (issue 7): every case of the reliability report through the real graph (kills,
# intruders, bad input, link faults, a bad configuration). About 10 minutes.
bench-reliability: build
	./env.sh python -m sinus_bringup.benchmark reliability --out bags/bench/reliability

# The diagnosis thresholds (sinus_fdi_observer/config/diagnosis.yaml) from healthy runs on
# seeds 100-104, never the benchmark's. Run after `make model`. About 6 minutes.
calibrate: build
	./env.sh python -m sinus_bringup.calibrate_fdi --work bags/calibration --margin 2.0

lint: venv
	$(VENV)/bin/ruff check src test
	$(VENV)/bin/ruff format --check src test

typecheck: venv
	$(VENV)/bin/mypy $(shell cat .mypy-cores)

unit: build
	./env.sh python -m pytest -q src

integration: build
	./env.sh python -m pytest -q test

test: build lint typecheck
	./env.sh python -m pytest -q src test

clean:
	rm -rf build install log $(STAMPS)/build

distclean: clean
	rm -rf $(VENV) $(STAMPS)
