# Workspace entry points. `make demo` and `make test` are the two a newcomer needs.
SHELL := /bin/bash
PY ?= python3
VENV := .venv
STAMPS := .stamps
ROS_SYSTEM := $(wildcard /opt/ros/jazzy/setup.bash)
SRC_FILES := $(shell find src -type f -not -path '*/__pycache__/*' 2>/dev/null)

.PHONY: all venv build demo test lint typecheck unit integration clean distclean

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
	@touch $@

build: log $(STAMPS)/build
log:
	@mkdir -p log

demo: build
	./env.sh python -m sinus_bringup.demo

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
