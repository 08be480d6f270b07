# pulsatile_pump: one-command set-up, build, demo and tests.
#   make demo   the main job on the built-in simulated rig
#   make test   the whole test suite
# Both create .venv, install Debian packages when missing, build the workspace with colcon
# (as a lab does on a real ROS 2 Jazzy install) and run from install/.

SHELL := /bin/bash
PYTHON ?= python3
VENV := $(CURDIR)/.venv
STAMP := $(VENV)/.installed
BUILD_STAMP := install/.built
PKG_SOURCES := $(shell find src -name '*.py' -o -name 'package.xml' -o -name 'setup.cfg' \
                 -o -name '*.msg' -o -name '*.srv' -o -name 'CMakeLists.txt' 2>/dev/null) \
               $(shell find config src/pulsatile_pump/launch -type f 2>/dev/null)

# DDS stays on loopback: every ROS process this Makefile starts inherits these.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 42
export RMW_IMPLEMENTATION ?= rmw_fastrtps_cpp
export PYTHONDONTWRITEBYTECODE := 1

NODE_BIN := $(CURDIR)/install/pulsatile_pump/lib/pulsatile_pump
IN_WS := source $(VENV)/bin/activate && source install/setup.sh && export PATH="$(NODE_BIN):$$PATH" &&

.PHONY: all venv debs build firmware live-client demo test test-fast lint bench sample-bags clean

all: build

debs:
	@tools/ensure_debs.sh

$(STAMP): requirements.txt requirements.lock tools/fix_wheel_cmake.py
	@tools/ensure_debs.sh
	@test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q -r requirements.txt -c requirements.lock
	$(VENV)/bin/python tools/fix_wheel_cmake.py $(VENV)
	@touch $@

venv: $(STAMP)

# The ros-jazzy wheels install their CMake packages into the venv: an ament_cmake package
# (pulsatile_pump_interfaces) finds them through these two paths, as it finds /opt/ros/jazzy.
WHEEL_PREFIX := export AMENT_PREFIX_PATH="$(VENV)$${AMENT_PREFIX_PATH:+:$$AMENT_PREFIX_PATH}" \
                CMAKE_PREFIX_PATH="$(VENV)$${CMAKE_PREFIX_PATH:+:$$CMAKE_PREFIX_PATH}" &&

$(BUILD_STAMP): $(STAMP) $(PKG_SOURCES) colcon.meta
	$(VENV)/bin/python tools/fix_wheel_cmake.py $(VENV)
	source $(VENV)/bin/activate && $(WHEEL_PREFIX) colcon --log-base log build --symlink-install \
	  --base-paths src --event-handlers console_direct-
	@touch $@

build: $(BUILD_STAMP)

firmware: $(STAMP)
	$(MAKE) -C firmware

# The live view's test client (npm @foxglove/ws-protocol, pinned by package-lock.json).
LIVE_CLIENT := test/live_client/node_modules/.package-lock.json
$(LIVE_CLIENT): $(STAMP) test/live_client/package.json test/live_client/package-lock.json
	npm ci --prefix test/live_client --no-audit --no-fund
	@touch $@

live-client: $(LIVE_CLIENT)

demo: build
	$(IN_WS) demo

test: build firmware live-client
	$(IN_WS) python -m pytest test

test-fast: build
	$(IN_WS) python -m pytest test/unit -q

lint: $(STAMP)
	$(VENV)/bin/ruff check src test bench tools

bench: build firmware
	$(IN_WS) for b in bench/*.py; do echo "== $$b"; python -P $$b || exit 1; done

sample-bags: build
	$(IN_WS) python -m pulsatile_pump.analysis.sample_bags

clean:
	rm -rf build install log
	$(MAKE) -C firmware clean
