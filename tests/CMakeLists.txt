find_package(GTest REQUIRED)
include(GoogleTest)

# One test program per library, its files mirroring src/mocha/<library>/; each links its library
# and the test helpers it needs, nothing more:
#   test_util      synthetic skeletons and motion, temporary folders, running commands (core)
#   parity_data    the reference's parity vectors as tensors (libtorch)
#   data_fixtures  synthetic datasets on disk (format)
#   model_fixtures tiny trained bundles (train): for the tests that need a trained model
add_library(mocha_test_util STATIC test_util.cpp)
target_include_directories(mocha_test_util PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_options(mocha_test_util PRIVATE ${MOCHA_WARNINGS})
target_compile_definitions(mocha_test_util PUBLIC MOCHA_SHARED_DIR="${MOCHA_SHARED_DIR}"
  MOCHA_TOOL_PATH="$<TARGET_FILE:mocha>" MOCHA_SOURCE_DIR="${CMAKE_SOURCE_DIR}" MOCHA_TEST_CACHE_DIR="${CMAKE_BINARY_DIR}/test-cache")
target_link_libraries(mocha_test_util PUBLIC mocha_core GTest::gtest GTest::gtest_main nlohmann_json::nlohmann_json)

add_library(mocha_test_parity STATIC parity_data.cpp)
target_compile_options(mocha_test_parity PRIVATE ${MOCHA_WARNINGS})
target_link_libraries(mocha_test_parity PUBLIC mocha_test_util ${TORCH_LIBRARIES})

add_library(mocha_data_fixtures STATIC data_fixtures.cpp)
target_compile_options(mocha_data_fixtures PRIVATE ${MOCHA_WARNINGS})
target_link_libraries(mocha_data_fixtures PUBLIC mocha_test_util mocha_format)

add_library(mocha_model_fixtures STATIC model_fixtures.cpp)
target_compile_options(mocha_model_fixtures PRIVATE ${MOCHA_WARNINGS})
target_precompile_headers(mocha_model_fixtures PRIVATE <torch/torch.h>)
target_link_libraries(mocha_model_fixtures PUBLIC mocha_data_fixtures mocha_train)

# mocha_test(<library> LIBS <targets>... [TORCH]): tests/<library>/*_test.cpp as mocha_<library>_tests.
function(mocha_test lib)
  cmake_parse_arguments(T "TORCH" "" "LIBS;SOURCES" ${ARGN})
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${lib}/*_test.cpp)
  add_executable(mocha_${lib}_tests ${sources} ${T_SOURCES})
  target_compile_options(mocha_${lib}_tests PRIVATE ${MOCHA_WARNINGS})
  target_link_libraries(mocha_${lib}_tests PRIVATE ${T_LIBS} mocha_test_util)
  if(T_TORCH)
    target_precompile_headers(mocha_${lib}_tests PRIVATE <torch/torch.h> <gtest/gtest.h>)
  else()
    target_precompile_headers(mocha_${lib}_tests PRIVATE <gtest/gtest.h>)
  endif()
  # Tests that run the command line or load the C library need them built.
  add_dependencies(mocha_${lib}_tests mocha mocha_shared)
  gtest_discover_tests(mocha_${lib}_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 1800)
endfunction()

mocha_test(core LIBS mocha_core)
mocha_test(format LIBS mocha_format)
mocha_test(live LIBS mocha_live)
mocha_test(nn LIBS mocha_nn mocha_test_parity TORCH)
mocha_test(runtime LIBS mocha_runtime mocha_model_fixtures)
mocha_test(stream LIBS mocha_stream mocha_model_fixtures)
mocha_test(data LIBS mocha_data mocha_data_fixtures)
mocha_test(train LIBS mocha_train mocha_model_fixtures mocha_test_parity TORCH)
mocha_test(eval LIBS mocha_eval mocha_model_fixtures TORCH)
mocha_test(view LIBS mocha_view)
# The command line: its programs run as a user runs them, and its flag validators in-process.
mocha_test(tools LIBS mocha_eval mocha_view mocha_stream mocha_model_fixtures CLI11::CLI11 SOURCES ${CMAKE_SOURCE_DIR}/tools/mocha/options.cpp)
target_include_directories(mocha_tools_tests PRIVATE ${CMAKE_SOURCE_DIR}/tools)

# The C API from C: a program that links libmocha.so alone, and the same calls from Python.
add_executable(mocha_capi_test capi/mocha_c_test.c)
set_target_properties(mocha_capi_test PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON)
target_compile_options(mocha_capi_test PRIVATE ${MOCHA_WARNINGS} -Wpedantic)
target_link_libraries(mocha_capi_test PRIVATE mocha_shared m)
add_test(NAME CApi.FromC COMMAND mocha_capi_test ${CMAKE_SOURCE_DIR}/models/mocha-cpu.mocha)
set_tests_properties(CApi.FromC PROPERTIES TIMEOUT 300)
find_package(Python3 COMPONENTS Interpreter)
if(Python3_FOUND)
  add_test(NAME CApi.FromPythonCtypes COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/capi/ctypes_test.py
    $<TARGET_FILE:mocha_shared> ${CMAKE_SOURCE_DIR}/models/mocha-cpu.mocha)
  set_tests_properties(CApi.FromPythonCtypes PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77)
endif()

# The installed package: cmake --install into a temporary prefix, examples/stream built against
# it with find_package(mocha) and run, a C program built with pkg-config alone.
add_test(NAME Install.ExampleBuildsAgainstTheInstalledPackage
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/install/check_install.sh ${CMAKE_BINARY_DIR} ${CMAKE_SOURCE_DIR})
set_tests_properties(Install.ExampleBuildsAgainstTheInstalledPackage PROPERTIES TIMEOUT 600
  ENVIRONMENT "MOCHA_SHARED_DIR=${MOCHA_SHARED_DIR}")
