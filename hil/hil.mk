# The virtual PDMS board (HIL rig): the simavr harness and its self-test firmware, built into the same
# native build tree as the other C++ targets. Included by the top-level Makefile.
#   make hil      build build/native/hil/harness/pnav-hil-harness (+ selftest.elf)

HIL_TARGETS := pnav-hil-harness pnav-hil-selftest
# The HIL tests and benchmarks run the product firmware: build it when its makefile is there.
HIL_FIRMWARE := $(if $(wildcard firmware/firmware.mk),firmware)

.PHONY: hil
hil: setup
	cmake -S . -B $(NATIVE_BUILD) -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo >/dev/null
	cmake --build $(NATIVE_BUILD) --target $(HIL_TARGETS)

test-prereqs: hil $(HIL_FIRMWARE)
bench-prereqs: hil $(HIL_FIRMWARE)
