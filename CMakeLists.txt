cmake_minimum_required(VERSION 3.25)
project(mocha VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(MOCHA_WERROR "Treat warnings as errors (on in CI)" OFF)
option(MOCHA_BUILD_TESTS "Build the GoogleTest suite" ON)
option(MOCHA_BUILD_BENCH "Build the benchmark programs under bench/" ON)
option(MOCHA_ALLOW_REFERENCE_BLAS "Configure even when libblas.so.3 is the slow reference BLAS" OFF)

set(MOCHA_WARNINGS -Wall -Wextra)
if(MOCHA_WERROR)
  list(APPEND MOCHA_WARNINGS -Werror)
endif()

# The fuzz build (scripts/fuzz.sh): clang with libFuzzer and sanitizers, the libraries that read
# outside bytes and the targets under fuzz/ only; no libtorch.
option(MOCHA_FUZZ "Build only the fuzz targets (clang, libFuzzer, ASan and UBSan)" OFF)

find_package(Threads REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
include(cmake/EmbedFiles.cmake)
# Where ../shared/datasets lives for the real-data tests, the benchmarks and the fuzz corpus.
get_filename_component(MOCHA_DEFAULT_SHARED "${CMAKE_SOURCE_DIR}/../shared" ABSOLUTE)
set(MOCHA_SHARED_DIR "${MOCHA_DEFAULT_SHARED}" CACHE PATH "Folder holding datasets/ and reference/")
if(MOCHA_FUZZ)
  add_subdirectory(src)
  add_subdirectory(fuzz)
  return()
endif()

find_package(CLI11 REQUIRED)
find_package(Torch REQUIRED)
# oneDNN (Debian: libdnnl-dev, the same library libtorch links): the runtime's packed dense
# products (src/mocha/nn/packed.h). Optional: without it (or when it cannot be used) the
# configure warns and the runtime falls back to libtorch's products.
option(MOCHA_WITH_ONEDNN "Packed matrix products through oneDNN in the runtime" ON)
set(MOCHA_ONEDNN_FOUND OFF)
if(MOCHA_WITH_ONEDNN)
  include(cmake/FindOneDNNForMocha.cmake)
endif()
include(cmake/CheckBlas.cmake)

add_subdirectory(src)
add_subdirectory(tools)
if(MOCHA_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(MOCHA_BUILD_BENCH)
  add_subdirectory(bench)
endif()
