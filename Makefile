# pnav: one entry point for set-up, build, tests, benchmarks and the demo.
# Area makefiles (firmware/firmware.mk, protocol/protocol.mk, hil/hil.mk, ...) add their own targets.

SHELL := /bin/bash
.DEFAULT_GOAL := help

VENV ?= .venv
PY := $(VENV)/bin/python
BUILD ?= build
NATIVE_BUILD := $(BUILD)/native
SYSTEM_PYTHON ?= /usr/bin/python3

# Every Debian package the project needs (build, firmware toolchain, simulator, tests).
APT_PACKAGES := build-essential cmake ninja-build pkg-config googletest libgtest-dev \
	python3-venv python3-dev clang-format \
	gcc-avr binutils-avr avr-libc arduino-core-avr avrdude \
	simavr libsimavr-dev libsimavrparts1 libelf-dev systemd

PY_DIRS := $(wildcard host sim hil tests protocol)
SETUP_STAMP := $(BUILD)/.setup-apt
VENV_STAMP := $(VENV)/.installed

.PHONY: help setup test test-native test-python lint format bench generate demo clean

help:
	@echo "make setup     install Debian packages and the Python venv (idempotent)"
	@echo "make test      set up, build, run every test (native C++ and pytest) and the linters"
	@echo "make bench     run the benchmarks; table on stdout, JSON under $(BUILD)/bench/"
	@echo "make generate  regenerate the protocol codecs and docs from protocol/pdms.toml"
	@echo "make firmware  build the PDMS firmware (.elf/.hex) with Debian's avr-gcc"
	@echo "make demo      the virtual robot with the real firmware and the agent"

setup: $(SETUP_STAMP) $(VENV_STAMP)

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

$(VENV_STAMP): pyproject.toml $(SETUP_STAMP)
	@test -x $(PY) || $(SYSTEM_PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[sim,dev]'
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

clean:
	rm -rf $(BUILD)

# Area makefiles add prerequisites to these.
.PHONY: test-prereqs bench-prereqs
test-prereqs:
bench-prereqs:

-include protocol/protocol.mk firmware/firmware.mk hil/hil.mk sim/sim.mk
