# A tiny tool that links the installed rigidseg C++ library, as a user's program would.
cmake_minimum_required(VERSION 3.18)
project(rigidseg_consumer LANGUAGES CXX)
find_package(rigidseg 0.1 CONFIG REQUIRED)
add_executable(rigidseg_consumer main.cpp)
target_link_libraries(rigidseg_consumer PRIVATE rigidseg::core)
