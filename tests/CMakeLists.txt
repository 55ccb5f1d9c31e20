find_package(GTest REQUIRED)
include(GoogleTest)

# One test file per unit, mirroring src/.
file(GLOB_RECURSE MOCHA_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
# The command line's validators are tested in-process too (tests/tools/options_test.cpp).
add_executable(mocha_tests ${MOCHA_TEST_SOURCES} test_util.cpp offline_fixtures.cpp parity_data.cpp
  ${CMAKE_SOURCE_DIR}/tools/mocha/options.cpp)
target_compile_options(mocha_tests PRIVATE ${MOCHA_WARNINGS})
target_include_directories(mocha_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_SOURCE_DIR}/tools)
target_precompile_headers(mocha_tests PRIVATE <torch/torch.h> <gtest/gtest.h>)
target_link_libraries(mocha_tests PRIVATE mocha_offline mocha_view GTest::gtest GTest::gtest_main nlohmann_json::nlohmann_json CLI11::CLI11)
target_compile_definitions(mocha_tests PRIVATE MOCHA_SHARED_DIR="${MOCHA_SHARED_DIR}"
  MOCHA_TOOL_PATH="$<TARGET_FILE:mocha>" MOCHA_SOURCE_DIR="${CMAKE_SOURCE_DIR}" MOCHA_TEST_CACHE_DIR="${CMAKE_BINARY_DIR}/test-cache")
add_dependencies(mocha_tests mocha)
gtest_discover_tests(mocha_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 1800)
