# pnav: one entry point for set-up, build, tests, benchmarks and the demo.
# Area makefiles (firmware/firmware.mk, protocol/protocol.mk, hil/hil.mk, ...) add their own targets.

SHELL := /bin/bash
.DEFAULT_GOAL := help

VENV ?= .venv
PY := $(VENV)/bin/python
BUILD ?= build
NATIVE_BUILD := $(BUILD)/native
SYSTEM_PYTHON ?= /usr/bin/python3

# ROS 1 from Debian (ros_comm 1.15.15) for the system interpreter: roscore, rospy, rosbag, rostopic, rosparam,
# dynamic_reconfigure and the messages of the paper's navigation stack (pnav agent --ros1, tests/ros/ros1).
# Defined before APT_PACKAGES, which := expands at once.
ROS1_APT_PACKAGES := python3-roslaunch python3-rosmaster rosout python3-rospy python3-rosbag \
	python3-rostopic python3-rosparam python3-rosnode python3-rosservice python3-dynamic-reconfigure \
	python3-std-msgs python3-geometry-msgs python3-sensor-msgs python3-nav-msgs python3-tf2-msgs

# Every Debian package the project needs (build, firmware toolchain, simulator, tests).
APT_PACKAGES := build-essential cmake ninja-build pkg-config googletest libgtest-dev \
	python3-venv python3-dev clang-format \
	gcc-avr binutils-avr avr-libc arduino-core-avr avrdude \
	simavr libsimavr-dev libsimavrparts1 libelf-dev systemd \
	$(ROS1_APT_PACKAGES)


PY_DIRS := $(wildcard host sim hil tests protocol)
SETUP_STAMP := $(BUILD)/.setup-apt
VENV_STAMP := $(VENV)/.installed
VENV_SITE_STAMP := $(VENV)/.system-site-packages

.PHONY: help setup test test-native test-python lint format bench generate demo experiment clean

help:
	@echo "make setup     install Debian packages and the Python venv (idempotent)"
	@echo "make test      set up, build, run every test (native C++ and pytest) and the linters"
	@echo "make bench     run the benchmarks; table on stdout, JSON under $(BUILD)/bench/"
	@echo "make generate  regenerate the protocol codecs and docs from protocol/pdms.toml"
	@echo "make firmware  build the PDMS firmware (.elf/.hex) with Debian's avr-gcc"
	@echo "make demo      the four testing cases, one loop each, in the rig: the comparison table and"
	@echo "               the report under $(BUILD)/demo/"
	@echo "make experiment  five loops of every case in every world: reports under $(BUILD)/experiment/"

setup: $(SETUP_STAMP) $(VENV_SITE_STAMP) $(VENV_STAMP)

$(SETUP_STAMP): Makefile
	@missing=""; for p in $(APT_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "setup: installing Debian packages:$$missing"; \
	  SUDO=""; [ "$$(id -u)" = 0 ] || SUDO=sudo; \
	  $$SUDO apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-install-recommends $$missing; \
	else echo "setup: Debian packages present"; fi
	@mkdir -p $(BUILD) && touch $@

# The three distributions (host `pnav` with its `train` and `ros2` extras, `pnav-sim`, `pnav-hil`) editable,
# and the workspace's `dev` group (pyproject.toml; pip >= 25.1 reads dependency groups).
PROJECTS := host/pyproject.toml sim/pyproject.toml hil/pyproject.toml

# The venv sees the system's site packages (Debian's rospy and messages); its own packages come first.
# A venv made without them is switched over in place (its pyvenv.cfg), once.
$(VENV_SITE_STAMP): | $(SETUP_STAMP)
	@test -x $(PY) || $(SYSTEM_PYTHON) -m venv --system-site-packages $(VENV)
	@sed -i 's/^include-system-site-packages = false$$/include-system-site-packages = true/' $(VENV)/pyvenv.cfg
	@touch $@

$(VENV_STAMP): pyproject.toml $(PROJECTS) | $(SETUP_STAMP) $(VENV_SITE_STAMP)
	$(PY) -m pip install -q --upgrade 'pip>=25.1'
	$(PY) -m pip install -q -e './host[train,ros2]' -e ./sim -e ./hil --group dev
	@touch $@

# Native C++: protocol codec tests, firmware library tests, the simavr harness.
test-native: setup test-prereqs
	cmake -S . -B $(NATIVE_BUILD) -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo >/dev/null
	cmake --build $(NATIVE_BUILD)
	cd $(NATIVE_BUILD) && ctest --output-on-failure

test-python: setup test-prereqs
	$(PY) -m pytest

lint: setup
	$(PY) -m ruff check $(PY_DIRS)
	$(PY) -m ruff format --check $(PY_DIRS)
	$(PY) -m mypy
	@files=$$(git ls-files '*.cpp' '*.h' '*.hpp' '*.c' | grep -v '^build/'); \
	if [ -n "$$files" ]; then clang-format --dry-run -Werror $$files; fi

format: setup
	$(PY) -m ruff format $(PY_DIRS)
	$(PY) -m ruff check --fix $(PY_DIRS)
	@files=$$(git ls-files '*.cpp' '*.h' '*.hpp' '*.c'); [ -z "$$files" ] || clang-format -i $$files

test: setup test-prereqs test-native test-python lint

bench: setup bench-prereqs
	PNAV_BUILD_DIR=$(abspath $(BUILD)) $(PY) tests/bench/run.py --out $(BUILD)/bench

# The main job: the paper's four testing cases (SP, SP+uDVFS, pNav+uDVFS, pNav), one loop each on the
# default world (the TurtleBot Waffle in the TurtleBot3 world), each with the agent's code in the rig: the
# real firmware in simavr, the virtual CiA 402 drives, the virtual Jetson. Prints the comparison table;
# the report (report.md, report.json, figures/, one bag and one .rrd per case) is written to build/demo/.
DEMO_DIR := $(BUILD)/demo
demo: setup firmware hil
	@rm -rf $(DEMO_DIR)
	$(PY) -m pnav experiment --cases SP,SP+uDVFS,pNav+uDVFS,pNav --loops 1 --world turtlebot3 --jobs 2 \
	  --out $(DEMO_DIR)

# The full evaluation: five loops of every case in every world (TurtleBot Waffle in turtlebot3, Donkey in
# office and warehouse), one report per world under build/experiment/WORLD/.
EXPERIMENT_DIR := $(BUILD)/experiment
EXPERIMENT_WORLDS := turtlebot3 office warehouse
EXPERIMENT_LOOPS ?= 5
experiment: setup firmware hil
	@rm -rf $(EXPERIMENT_DIR)
	@set -e; for world in $(EXPERIMENT_WORLDS); do \
	  echo "experiment: $$world, $(EXPERIMENT_LOOPS) loops per case"; \
	  $(PY) -m pnav experiment --loops $(EXPERIMENT_LOOPS) --world $$world --jobs 2 \
	    --out $(EXPERIMENT_DIR)/$$world; \
	done

clean:
	rm -rf $(BUILD)

# Area makefiles add prerequisites to these.
.PHONY: test-prereqs bench-prereqs
test-prereqs:
bench-prereqs:

-include protocol/protocol.mk firmware/firmware.mk hil/hil.mk sim/sim.mk
