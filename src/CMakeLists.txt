# Runtime library: skeleton, maths, BVH, features; later network inference, the online
# characterizer and streaming. It never depends on the offline library.
file(GLOB MOCHA_PROFILE_FILES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/data/profiles/*.json)
mocha_embed_files(OUT ${CMAKE_CURRENT_BINARY_DIR}/builtin_profiles.cpp FUNCTION builtinProfileFiles
  FILES ${MOCHA_PROFILE_FILES})

add_library(mocha_runtime STATIC
  ${CMAKE_CURRENT_BINARY_DIR}/builtin_profiles.cpp
  mocha/runtime/profile.cpp
  mocha/runtime/error.cpp
  mocha/runtime/io.cpp
  mocha/runtime/math.cpp
  mocha/runtime/skeleton.cpp
  mocha/runtime/bvh.cpp
  mocha/runtime/motion_ops.cpp
  mocha/runtime/features.cpp
  mocha/runtime/model_bundle.cpp
  mocha/runtime/json_io.cpp
  mocha/runtime/foot_ik.cpp
  mocha/runtime/pose_filter.cpp
)
target_include_directories(mocha_runtime PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_options(mocha_runtime PRIVATE ${MOCHA_WARNINGS})
target_link_libraries(mocha_runtime PUBLIC Threads::Threads nlohmann_json::nlohmann_json)

file(GLOB MOCHA_CHARACTER_FILES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/data/characters/*.json)
mocha_embed_files(OUT ${CMAKE_CURRENT_BINARY_DIR}/builtin_characters.cpp FUNCTION builtinCharacterFiles
  FILES ${MOCHA_CHARACTER_FILES})

# Offline formats without libtorch: datasets, characters, dataset caches, checkpoint headers, plots.
# The fuzz build (MOCHA_FUZZ) stops here: it needs no libtorch.
add_library(mocha_data STATIC
  ${CMAKE_CURRENT_BINARY_DIR}/builtin_characters.cpp
  mocha/offline/character.cpp
  mocha/offline/dataset.cpp
  mocha/offline/dataset_cache.cpp
  mocha/offline/plot.cpp
  mocha/offline/progress.cpp
  mocha/offline/train/checkpoint.cpp
)
target_compile_definitions(mocha_data PRIVATE MOCHA_SHARED_DIR="${MOCHA_SHARED_DIR}")
target_compile_options(mocha_data PRIVATE ${MOCHA_WARNINGS})
target_link_libraries(mocha_data PUBLIC mocha_runtime PRIVATE nlohmann_json::nlohmann_json)
if(MOCHA_FUZZ)
  return()
endif()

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
add_library(mocha_view STATIC ${CMAKE_CURRENT_BINARY_DIR}/builtin_viewer.cpp mocha/view/page.cpp mocha/view/render.cpp)
target_compile_options(mocha_view PRIVATE ${MOCHA_WARNINGS})
target_link_libraries(mocha_view PUBLIC mocha_runtime PRIVATE nlohmann_json::nlohmann_json)

# Network inference (libtorch): graphs, the generator. Part of the runtime layer; a library of its
# own so that only these files pay for torch's headers (precompiled).
add_library(mocha_nn STATIC
  mocha/runtime/nn/graph.cpp
  mocha/runtime/nn/generator.cpp
  mocha/runtime/nn/ncm.cpp
  mocha/runtime/nn/character_model.cpp
  mocha/runtime/nn/characterizer.cpp
  mocha/runtime/nn/reference_names.cpp
  mocha/runtime/nn/packed.cpp
)
target_compile_options(mocha_nn PRIVATE ${MOCHA_WARNINGS})
target_link_libraries(mocha_nn PUBLIC mocha_runtime ${TORCH_LIBRARIES} PRIVATE nlohmann_json::nlohmann_json)
target_precompile_headers(mocha_nn PRIVATE <torch/torch.h>)
if(MOCHA_ONEDNN_FOUND)
  target_compile_definitions(mocha_nn PRIVATE MOCHA_HAVE_ONEDNN)
  target_link_libraries(mocha_nn PRIVATE mocha::onednn)
endif()

# Offline library: training and evaluation. Links the runtime, its networks and the data library.
add_library(mocha_offline STATIC
  mocha/offline/train/losses.cpp
  mocha/offline/train/stage1.cpp
  mocha/offline/train/stage2.cpp
  mocha/offline/eval/metrics.cpp
  mocha/offline/eval/classifier.cpp
  mocha/offline/eval/evaluate.cpp
  mocha/offline/eval/tsne.cpp
  mocha/offline/train/trainer.cpp
)
target_precompile_headers(mocha_offline PRIVATE <torch/torch.h>)
target_compile_options(mocha_offline PRIVATE ${MOCHA_WARNINGS})
target_link_libraries(mocha_offline PUBLIC mocha_runtime mocha_data mocha_nn PRIVATE nlohmann_json::nlohmann_json)
