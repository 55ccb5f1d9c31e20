# A streaming consumer built against an installed mocha, as an application would be:
#   cmake --install build --prefix /tmp/mocha
#   cmake -S examples/stream -B /tmp/stream -DCMAKE_PREFIX_PATH=/tmp/mocha && cmake --build /tmp/stream
#   /tmp/stream/mocha_stream models/mocha-cpu.mocha feminine walk.bvh
cmake_minimum_required(VERSION 3.16)
project(mocha_stream LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
find_package(mocha 0.1 REQUIRED)
add_executable(mocha_stream stream.cpp)
target_link_libraries(mocha_stream PRIVATE mocha::runtime)
