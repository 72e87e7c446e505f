# Native (host) builds: the protocol codec tests and fuzzer, the firmware library's unit tests,
# and the simavr harness. The AVR firmware itself is built by firmware/firmware.mk with avr-gcc.
cmake_minimum_required(VERSION 3.20)
project(pnav_native C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
add_compile_options(-Wall -Wextra -Werror)

option(PNAV_SANITIZE "Build unit tests with AddressSanitizer and UBSan" ON)
set(PNAV_SANITIZER_FLAGS -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)

find_package(GTest REQUIRED)
include(GoogleTest)
enable_testing()

# Each area owns its CMakeLists.txt; an area that does not exist yet is skipped.
foreach(area protocol/tests firmware/test hil/harness)
  if(EXISTS ${CMAKE_SOURCE_DIR}/${area}/CMakeLists.txt)
    add_subdirectory(${area})
  endif()
endforeach()
