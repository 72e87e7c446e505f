# Native tests of the generated PDMS codec: GoogleTest (vectors + unit tests) and the fuzz driver, both under
# AddressSanitizer/UBSan; an avr-g++ -std=gnu++11 compile check of the header; the decoder benchmark binary.
add_library(pnav_pdms_protocol INTERFACE)
target_include_directories(pnav_pdms_protocol INTERFACE ${CMAKE_SOURCE_DIR}/firmware/lib/pnav_protocol)

function(pdms_sanitize target)
  if(PNAV_SANITIZE)
    target_compile_options(${target} PRIVATE ${PNAV_SANITIZER_FLAGS})
    target_link_options(${target} PRIVATE ${PNAV_SANITIZER_FLAGS})
  endif()
endfunction()

add_executable(pdms_protocol_tests test_codec.cpp test_vectors.cpp)
target_link_libraries(pdms_protocol_tests PRIVATE pnav_pdms_protocol GTest::gtest_main)
pdms_sanitize(pdms_protocol_tests)
gtest_discover_tests(pdms_protocol_tests DISCOVERY_TIMEOUT 60)

add_executable(pdms_fuzz fuzz.cpp)
target_link_libraries(pdms_fuzz PRIVATE pnav_pdms_protocol)
pdms_sanitize(pdms_fuzz)
add_test(NAME pdms_fuzz_1M COMMAND pdms_fuzz --inputs 1000000 --seed 20261213)
set_tests_properties(pdms_fuzz_1M PROPERTIES TIMEOUT 120)

# Benchmark only (tests/bench/bench_protocol.py runs it): optimised, no sanitizers.
add_executable(pdms_bench bench.cpp)
target_link_libraries(pdms_bench PRIVATE pnav_pdms_protocol)
target_compile_options(pdms_bench PRIVATE -O2)

find_program(PDMS_AVR_GXX avr-g++)
if(PDMS_AVR_GXX)
  add_test(NAME pdms_header_avr_gnu11
           COMMAND ${PDMS_AVR_GXX} -mmcu=atmega2560 -DF_CPU=16000000L -Os -std=gnu++11 -fno-exceptions
                   -fno-threadsafe-statics -Wall -Wextra -Werror
                   -I${CMAKE_SOURCE_DIR}/firmware/lib/pnav_protocol
                   -o ${CMAKE_CURRENT_BINARY_DIR}/avr_check.elf ${CMAKE_CURRENT_SOURCE_DIR}/avr_check.cpp)
endif()

# Differential testing against the Python decoder (tests/protocol/test_differential.py).
add_executable(pdms_decode_tool decode_tool.cpp)
target_link_libraries(pdms_decode_tool PRIVATE pnav_pdms_protocol)
pdms_sanitize(pdms_decode_tool)
