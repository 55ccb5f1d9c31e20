# Finds oneDNN (Debian: libdnnl-dev) without its package config file.
#
# Debian's dnnl-config.cmake is built with the OpenCL GPU runtime and calls
# find_package(OpenCL REQUIRED): on a machine without OpenCL's development files it aborts the
# whole configure, and QUIET cannot stop it. mocha uses oneDNN's CPU engine only, and libdnnl.so
# already names its own runtime dependencies (libOpenCL.so.1 among them), so the header and the
# library are all it needs.
#
# Sets MOCHA_ONEDNN_FOUND and MOCHA_ONEDNN_VERSION, and defines the imported target
# mocha::onednn. When anything is missing or too old it warns with the reason and the package to
# install; it never fails the configure.
set(MOCHA_ONEDNN_FOUND OFF)
set(_mocha_onednn_why "")
find_path(MOCHA_ONEDNN_INCLUDE_DIR oneapi/dnnl/dnnl.hpp)
find_library(MOCHA_ONEDNN_LIBRARY NAMES dnnl)
if(NOT MOCHA_ONEDNN_INCLUDE_DIR)
  set(_mocha_onednn_why "header oneapi/dnnl/dnnl.hpp not found")
elseif(NOT MOCHA_ONEDNN_LIBRARY)
  set(_mocha_onednn_why "library libdnnl.so not found")
else()
  file(STRINGS "${MOCHA_ONEDNN_INCLUDE_DIR}/oneapi/dnnl/dnnl_version.h" _mocha_onednn_lines
       REGEX "^#define DNNL_VERSION_(MAJOR|MINOR|PATCH) +[0-9]+")
  set(MOCHA_ONEDNN_VERSION "")
  foreach(part MAJOR MINOR PATCH)
    string(REGEX MATCH "DNNL_VERSION_${part} +([0-9]+)" _m "${_mocha_onednn_lines}")
    list(APPEND MOCHA_ONEDNN_VERSION "${CMAKE_MATCH_1}")
  endforeach()
  list(JOIN MOCHA_ONEDNN_VERSION "." MOCHA_ONEDNN_VERSION)
  # The packed products use the oneDNN 2.x API (primitive descriptors built from op descriptors).
  if(NOT MOCHA_ONEDNN_VERSION MATCHES "^2\\.([6-9]|[1-9][0-9])")
    set(_mocha_onednn_why "version ${MOCHA_ONEDNN_VERSION} found; mocha needs 2.6 or a later 2.x")
  else()
    # The library must link on its own: a broken install (say, a missing libOpenCL.so.1) shows here
    # rather than as a link error deep in the build.
    try_compile(_mocha_onednn_links "${CMAKE_BINARY_DIR}/onednn-check"
      SOURCES "${CMAKE_CURRENT_LIST_DIR}/onednn_check.cpp"
      CMAKE_FLAGS "-DINCLUDE_DIRECTORIES=${MOCHA_ONEDNN_INCLUDE_DIR}"
      LINK_LIBRARIES "${MOCHA_ONEDNN_LIBRARY}"
      CXX_STANDARD 17
      OUTPUT_VARIABLE _mocha_onednn_out)
    if(_mocha_onednn_links)
      set(MOCHA_ONEDNN_FOUND ON)
    else()
      set(_mocha_onednn_why "a test program including oneapi/dnnl/dnnl.hpp did not compile and link against ${MOCHA_ONEDNN_LIBRARY}")
    endif()
  endif()
endif()

if(MOCHA_ONEDNN_FOUND)
  message(STATUS "mocha: oneDNN ${MOCHA_ONEDNN_VERSION} (${MOCHA_ONEDNN_LIBRARY})")
  if(NOT TARGET mocha::onednn)
    add_library(mocha::onednn SHARED IMPORTED)
    set_target_properties(mocha::onednn PROPERTIES
      IMPORTED_LOCATION "${MOCHA_ONEDNN_LIBRARY}"
      INTERFACE_INCLUDE_DIRECTORIES "${MOCHA_ONEDNN_INCLUDE_DIR}")
  endif()
else()
  message(WARNING "mocha: oneDNN not usable (${_mocha_onednn_why}). The runtime is built with "
                  "libtorch's matrix products instead (slower: see the README). To use oneDNN: "
                  "apt-get install libdnnl-dev, then configure again.")
endif()
