# Benchmark programs: each prints its figures; none is a test.
add_executable(dataset_features_bench dataset_features_bench.cpp)
target_compile_options(dataset_features_bench PRIVATE ${MOCHA_WARNINGS})
target_link_libraries(dataset_features_bench PRIVATE mocha_data)

add_executable(stage1_train_bench stage1_train_bench.cpp)
target_compile_options(stage1_train_bench PRIVATE ${MOCHA_WARNINGS})
target_link_libraries(stage1_train_bench PRIVATE mocha_train)
target_precompile_headers(stage1_train_bench PRIVATE <torch/torch.h>)

add_executable(characterizer_latency_bench characterizer_latency_bench.cpp)
target_compile_options(characterizer_latency_bench PRIVATE ${MOCHA_WARNINGS})
target_link_libraries(characterizer_latency_bench PRIVATE mocha_runtime mocha_nn)
target_precompile_headers(characterizer_latency_bench PRIVATE <torch/torch.h>)

add_executable(stream_jitter_bench stream_jitter_bench.cpp)
target_compile_options(stream_jitter_bench PRIVATE ${MOCHA_WARNINGS})
target_link_libraries(stream_jitter_bench PRIVATE mocha_eval)

add_executable(viewer_load_bench viewer_load_bench.cpp)
target_compile_options(viewer_load_bench PRIVATE ${MOCHA_WARNINGS})
target_link_libraries(viewer_load_bench PRIVATE mocha_data mocha_view nlohmann_json::nlohmann_json)

add_executable(live_bench live_bench.cpp)
target_compile_options(live_bench PRIVATE ${MOCHA_WARNINGS})
target_link_libraries(live_bench PRIVATE mocha_stream)

add_executable(distributed_train_bench distributed_train_bench.cpp)
target_compile_options(distributed_train_bench PRIVATE ${MOCHA_WARNINGS})
target_link_libraries(distributed_train_bench PRIVATE mocha_train)
target_precompile_headers(distributed_train_bench PRIVATE <torch/torch.h>)
