# The virtual PDMS board: simavr harness (native) and its self-test firmware (avr-gcc).
find_package(PkgConfig REQUIRED)
pkg_check_modules(SIMAVR REQUIRED IMPORTED_TARGET simavr)

add_executable(pnav-hil-harness pnav_hil_harness.c)
set_target_properties(pnav-hil-harness PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON)
# simavr's headers are not -Wextra clean: include them as system headers.
target_include_directories(pnav-hil-harness SYSTEM PRIVATE ${SIMAVR_INCLUDE_DIRS})
target_link_libraries(pnav-hil-harness PRIVATE ${SIMAVR_LINK_LIBRARIES} util m)

find_program(AVR_GCC avr-gcc)
if(AVR_GCC)
  set(SELFTEST_ELF ${CMAKE_CURRENT_BINARY_DIR}/selftest.elf)
  add_custom_command(
    OUTPUT ${SELFTEST_ELF}
    COMMAND ${AVR_GCC} -mmcu=atmega2560 -DF_CPU=16000000UL -Os -std=gnu11 -Wall -Wextra -Werror
            -o ${SELFTEST_ELF} ${CMAKE_CURRENT_SOURCE_DIR}/selftest/selftest.c
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/selftest/selftest.c
    COMMENT "avr-gcc: harness self-test firmware"
    VERBATIM)
  add_custom_target(pnav-hil-selftest ALL DEPENDS ${SELFTEST_ELF})
else()
  message(WARNING "avr-gcc not found: the harness self-test firmware is not built (make setup installs gcc-avr)")
endif()
