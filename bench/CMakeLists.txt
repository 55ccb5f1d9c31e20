# Benchmark programs: each prints its figures; none is a test.
add_executable(dataset_features_bench dataset_features_bench.cpp)
target_compile_options(dataset_features_bench PRIVATE ${MOCHA_WARNINGS})
target_link_libraries(dataset_features_bench PRIVATE mocha_offline)
