# A method plugin built against an installed mabdi-bench (or its build tree: -Dmabdi_bench_DIR=build).
cmake_minimum_required(VERSION 3.25)
project(mabdi_example_plugin LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(mabdi_bench CONFIG REQUIRED)
mabdi_bench_add_plugin(mabdi_example last_frame.cpp)
