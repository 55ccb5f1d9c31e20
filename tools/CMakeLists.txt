add_executable(mocha mocha/main.cpp mocha/cmd_bvh.cpp mocha/cmd_dataset.cpp)
target_compile_options(mocha PRIVATE ${MOCHA_WARNINGS})
target_link_libraries(mocha PRIVATE mocha_offline CLI11::CLI11 nlohmann_json::nlohmann_json)
set_target_properties(mocha PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
