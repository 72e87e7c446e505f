# Native unit tests of the portable firmware library (firmware/lib/pdms_core), with the sanitizers.
set(PDMS_CORE_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../lib/pdms_core/src)
set(PDMS_PROTOCOL_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../lib/pnav_protocol)
file(GLOB PDMS_CORE_SOURCES CONFIGURE_DEPENDS ${PDMS_CORE_DIR}/*.cpp)
file(GLOB PDMS_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)

add_library(pdms_core STATIC ${PDMS_CORE_SOURCES})
target_include_directories(pdms_core PUBLIC ${PDMS_CORE_DIR} ${PDMS_PROTOCOL_DIR})
if(PNAV_SANITIZE)
  target_compile_options(pdms_core PUBLIC ${PNAV_SANITIZER_FLAGS})
  target_link_options(pdms_core PUBLIC ${PNAV_SANITIZER_FLAGS})
endif()

add_executable(pdms_core_tests ${PDMS_TEST_SOURCES})
target_link_libraries(pdms_core_tests PRIVATE pdms_core GTest::gtest_main)
gtest_discover_tests(pdms_core_tests TEST_PREFIX "firmware." DISCOVERY_TIMEOUT 30)
