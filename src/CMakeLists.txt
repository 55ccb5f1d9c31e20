# One library per folder of src/mocha; each names what it depends on, and nothing depends on a
# library listed after it:
#
#   core     maths, skeletons, profiles, motion, features, foot IK, file helpers   (no torch)
#   format   BVH, the container framing, model bundles, checkpoint headers         (no torch)
#   live     the live protocols: OSC 1.0, VMC, Xsens MXTP, UDP sockets             (no torch)
#   nn       the networks and their packed inference (libtorch, oneDNN)
#   runtime  the streaming Characterizer; links nn privately: its header is torch-free
#   stream   a live performer: a stream's frames through the retarget and the Characterizer
#   capi     mocha.h, the C API, in the shared library libmocha (the installed runtime)
#   data     datasets, characters, dataset caches, augmentation, plots, progress     (no torch)
#   train    the trainer loop, losses, stage 1 and stage 2
#   eval     metrics, classifiers, the evaluation protocol
#   view     the viewer page and its headless capture
#
# Every object is position-independent, so that the runtime's closure can go into libmocha.so.
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

function(mocha_library name)
  cmake_parse_arguments(L "" "" "SOURCES" ${ARGN})
  add_library(${name} STATIC ${L_SOURCES})
  target_include_directories(${name} PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}> $<INSTALL_INTERFACE:include>)
  target_compile_options(${name} PRIVATE ${MOCHA_WARNINGS})
endfunction()

file(GLOB MOCHA_PROFILE_FILES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/data/profiles/*.json)
mocha_embed_files(OUT ${CMAKE_CURRENT_BINARY_DIR}/builtin_profiles.cpp FUNCTION builtinProfileFiles
  FILES ${MOCHA_PROFILE_FILES})
mocha_library(mocha_core SOURCES
  ${CMAKE_CURRENT_BINARY_DIR}/builtin_profiles.cpp
  mocha/core/error.cpp
  mocha/core/json.cpp
  mocha/core/file.cpp
  mocha/core/math.cpp
  mocha/core/skeleton.cpp
  mocha/core/profile.cpp
  mocha/core/motion_ops.cpp
  mocha/core/features.cpp
  mocha/core/foot_ik.cpp
  mocha/core/humanoid.cpp
  mocha/core/retarget.cpp
  mocha/core/pose_filter.cpp
)
target_link_libraries(mocha_core PUBLIC Threads::Threads PRIVATE nlohmann_json::nlohmann_json)

mocha_library(mocha_format SOURCES
  mocha/format/bvh.cpp
  mocha/format/network_motion.cpp
  mocha/format/container.cpp
  mocha/format/model_bundle.cpp
  mocha/format/checkpoint.cpp
)
target_link_libraries(mocha_format PUBLIC mocha_core PRIVATE nlohmann_json::nlohmann_json)

mocha_library(mocha_live SOURCES
  mocha/live/osc.cpp
  mocha/live/udp.cpp
  mocha/live/vmc.cpp
  mocha/live/vmc_rig.cpp
  mocha/live/mxtp.cpp
)
target_link_libraries(mocha_live PUBLIC mocha_core)

file(GLOB MOCHA_CHARACTER_FILES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/data/characters/*.json)
mocha_embed_files(OUT ${CMAKE_CURRENT_BINARY_DIR}/builtin_characters.cpp FUNCTION builtinCharacterFiles
  FILES ${MOCHA_CHARACTER_FILES})
mocha_library(mocha_data SOURCES
  ${CMAKE_CURRENT_BINARY_DIR}/builtin_characters.cpp
  mocha/data/augment.cpp
  mocha/data/character.cpp
  mocha/data/dataset.cpp
  mocha/data/dataset_cache.cpp
  mocha/data/plot.cpp
  mocha/data/progress.cpp
)
target_compile_definitions(mocha_data PRIVATE MOCHA_SHARED_DIR="${MOCHA_SHARED_DIR}")
target_link_libraries(mocha_data PUBLIC mocha_format PRIVATE nlohmann_json::nlohmann_json)
# The fuzz build (MOCHA_FUZZ) stops here: it needs no libtorch.
if(MOCHA_FUZZ)
  return()
endif()

# Only the files of nn, runtime, train and eval pay for torch's headers (precompiled).
mocha_library(mocha_nn SOURCES
  mocha/nn/graph.cpp
  mocha/nn/generator_options.cpp
  mocha/nn/cost.cpp
  mocha/nn/stgcn.cpp
  mocha/nn/transformer.cpp
  mocha/nn/body_patch.cpp
  mocha/nn/serialize.cpp
  mocha/nn/generator.cpp
  mocha/nn/ncm.cpp
  mocha/nn/character_model.cpp
  mocha/nn/bundle_storage.cpp
  mocha/nn/reference_names.cpp
  mocha/nn/packed.cpp
)
target_link_libraries(mocha_nn PUBLIC mocha_format ${TORCH_LIBRARIES} PRIVATE nlohmann_json::nlohmann_json)
target_precompile_headers(mocha_nn PRIVATE <torch/torch.h>)
if(MOCHA_ONEDNN_FOUND)
  target_compile_definitions(mocha_nn PRIVATE MOCHA_HAVE_ONEDNN)
  target_link_libraries(mocha_nn PRIVATE mocha::onednn)
endif()

# The runtime: applications include characterizer.h and never compile torch's headers.
mocha_library(mocha_runtime SOURCES mocha/runtime/characterizer.cpp)
target_link_libraries(mocha_runtime PUBLIC mocha_format PRIVATE mocha_nn nlohmann_json::nlohmann_json)
target_precompile_headers(mocha_runtime PRIVATE <torch/torch.h>)

# A live performer: a stream's frames through the retarget and the Characterizer (no torch
# headers: the runtime's are torch-free).
mocha_library(mocha_stream SOURCES mocha/stream/performer.cpp mocha/stream/session.cpp)
target_link_libraries(mocha_stream PUBLIC mocha_runtime mocha_live mocha_format)

# libmocha.so: the runtime with everything it needs (core, format, nn) and the C API, for
# applications, engines and Python (ctypes). It exports the C API (mocha_*) and the C++ API of
# namespace mocha; libtorch stays a private, dynamic dependency.
add_library(mocha_shared SHARED mocha/capi/mocha_c.cpp)
target_include_directories(mocha_shared PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/mocha/capi> $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}>
  $<INSTALL_INTERFACE:include>)
target_compile_options(mocha_shared PRIVATE ${MOCHA_WARNINGS})
target_compile_definitions(mocha_shared PRIVATE MOCHA_VERSION_STRING="${PROJECT_VERSION}")
# The whole of core, format and runtime goes in (their C++ API is the library's, used or not by
# the C API); nn and libtorch as far as they are needed.
target_link_libraries(mocha_shared PRIVATE mocha_runtime nlohmann_json::nlohmann_json)
target_link_options(mocha_shared PRIVATE
  "LINKER:--whole-archive" "$<TARGET_FILE:mocha_runtime>" "$<TARGET_FILE:mocha_format>" "$<TARGET_FILE:mocha_core>"
  "LINKER:--no-whole-archive"
  "LINKER:--version-script=${CMAKE_CURRENT_SOURCE_DIR}/mocha/capi/exports.map" "LINKER:--no-undefined")
set_target_properties(mocha_shared PROPERTIES OUTPUT_NAME mocha EXPORT_NAME runtime
  VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}
  LINK_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/mocha/capi/exports.map
  LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

# The viewer page (mocha view): viewer/page.html, viewer/viewer.js and three.js from the npm
# package pinned in viewer/package-lock.json (scripts/setup.sh runs `npm ci` there), compiled in.
set(MOCHA_THREE_DIR ${CMAKE_SOURCE_DIR}/viewer/node_modules/three)
set(MOCHA_VIEWER_FILES
  ${CMAKE_SOURCE_DIR}/viewer/page.html
  ${CMAKE_SOURCE_DIR}/viewer/viewer.js
  ${MOCHA_THREE_DIR}/build/three.module.min.js
  ${MOCHA_THREE_DIR}/examples/jsm/loaders/BVHLoader.js
  ${MOCHA_THREE_DIR}/examples/jsm/controls/OrbitControls.js)
foreach(f ${MOCHA_VIEWER_FILES})
  if(NOT EXISTS ${f})
    message(FATAL_ERROR "${f} is missing: the viewer needs three.js from npm; run scripts/setup.sh (or `npm ci` in viewer/)")
  endif()
endforeach()
mocha_embed_files(OUT ${CMAKE_CURRENT_BINARY_DIR}/builtin_viewer.cpp FUNCTION builtinViewerFiles FILES ${MOCHA_VIEWER_FILES})
mocha_library(mocha_view SOURCES ${CMAKE_CURRENT_BINARY_DIR}/builtin_viewer.cpp mocha/view/page.cpp mocha/view/render.cpp)
target_link_libraries(mocha_view PUBLIC mocha_format PRIVATE nlohmann_json::nlohmann_json)

mocha_library(mocha_train SOURCES
  mocha/train/losses.cpp
  mocha/train/trainer.cpp
  mocha/train/distributed.cpp
  mocha/train/launch.cpp
  mocha/train/stage1.cpp
  mocha/train/stage2.cpp
)
target_precompile_headers(mocha_train PRIVATE <torch/torch.h>)
# Gloo (Debian: libgloo-dev, the library libtorch's c10d was built with): its headers for
# ProcessGroupGloo's, its library for the transport devices they name.
find_path(MOCHA_GLOO_INCLUDE gloo/algorithm.h REQUIRED)
find_library(MOCHA_GLOO_LIBRARY gloo REQUIRED)
target_include_directories(mocha_train PRIVATE ${MOCHA_GLOO_INCLUDE})
target_link_libraries(mocha_train PUBLIC mocha_data mocha_nn PRIVATE nlohmann_json::nlohmann_json ${MOCHA_GLOO_LIBRARY})

mocha_library(mocha_eval SOURCES
  mocha/eval/metrics.cpp
  mocha/eval/classifier.cpp
  mocha/eval/calibrate.cpp
  mocha/eval/evaluate.cpp
  mocha/eval/tsne.cpp
)
target_precompile_headers(mocha_eval PRIVATE <torch/torch.h>)
target_link_libraries(mocha_eval PUBLIC mocha_train mocha_runtime PRIVATE nlohmann_json::nlohmann_json)

# What `cmake --install` puts in a prefix: libmocha.so, the headers of its C and C++ APIs, the
# CMake package (find_package(mocha) -> mocha::runtime) and mocha.pc.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
install(TARGETS mocha_shared EXPORT mochaTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(FILES mocha/capi/mocha.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
foreach(h core/error.h core/math.h core/skeleton.h core/profile.h core/motion_ops.h core/features.h
          core/foot_ik.h core/pose_filter.h core/humanoid.h core/retarget.h format/bvh.h format/model_bundle.h format/network_motion.h runtime/characterizer.h)
  get_filename_component(dir ${h} DIRECTORY)
  install(FILES mocha/${h} DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/mocha/${dir})
endforeach()
install(EXPORT mochaTargets NAMESPACE mocha:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/mocha)
configure_package_config_file(${CMAKE_SOURCE_DIR}/cmake/mochaConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/mochaConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/mocha)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/mochaConfigVersion.cmake COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/mochaConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/mochaConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/mocha)
# mocha.pc finds the prefix from its own place (${pcfiledir}), so `cmake --install --prefix P`
# gives a correct file for any P.
file(RELATIVE_PATH MOCHA_PC_TO_PREFIX "/p/${CMAKE_INSTALL_LIBDIR}/pkgconfig" "/p")
configure_file(${CMAKE_SOURCE_DIR}/cmake/mocha.pc.in ${CMAKE_CURRENT_BINARY_DIR}/mocha.pc @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/mocha.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
