# libFuzzer targets for every reader of outside bytes, built by scripts/fuzz.sh with clang,
# AddressSanitizer and UndefinedBehaviorSanitizer (the libraries get -fsanitize=fuzzer-no-link
# from the flags fuzz.sh passes, so their code is coverage-guided too).
find_package(GTest REQUIRED)  # tests/test_util.cpp, the synthetic seeds' generators

set(MOCHA_FUZZ_TARGETS bvh model_bundle checkpoint dataset_cache profile_json character_json osc)
foreach(name ${MOCHA_FUZZ_TARGETS})
  add_executable(fuzz_${name} ${name}_fuzz.cpp)
  target_link_libraries(fuzz_${name} PRIVATE mocha_data mocha_live)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_compile_options(fuzz_${name} PRIVATE ${MOCHA_WARNINGS})
endforeach()

add_executable(fuzz_seeds seeds.cpp ${CMAKE_SOURCE_DIR}/tests/test_util.cpp)
target_include_directories(fuzz_seeds PRIVATE ${CMAKE_SOURCE_DIR}/tests)
target_link_libraries(fuzz_seeds PRIVATE mocha_data mocha_live GTest::gtest)
target_compile_definitions(fuzz_seeds PRIVATE MOCHA_SHARED_DIR="${MOCHA_SHARED_DIR}")
