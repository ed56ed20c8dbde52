# OctoMap as a mabdi-bench method plugin, built outside the main project as a user would build theirs:
#   cmake -S plugins/octomap -B build/plugins/octomap-build -Dmabdi_bench_DIR=$PWD/build -DCMAKE_BUILD_TYPE=Release
#   cmake --build build/plugins/octomap-build
# libmabdi_octomap.so goes to mabdi_bench_PLUGIN_DIR (where mabdi-bench finds the bare name "octomap"),
# or to -DMABDI_PLUGIN_OUTPUT_DIR=...
cmake_minimum_required(VERSION 3.25)
project(mabdi_octomap_plugin LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type (a benchmarked method wants Release)" FORCE)
endif()

find_package(mabdi_bench CONFIG REQUIRED)
find_package(octomap REQUIRED)
find_package(nlohmann_json 3 CONFIG REQUIRED)

set(MABDI_PLUGIN_OUTPUT_DIR "" CACHE PATH "Folder for libmabdi_octomap.so (empty: mabdi_bench_PLUGIN_DIR)")
if(MABDI_PLUGIN_OUTPUT_DIR)
  set(_output_dir "${MABDI_PLUGIN_OUTPUT_DIR}")
elseif(mabdi_bench_PLUGIN_DIR)
  set(_output_dir "${mabdi_bench_PLUGIN_DIR}")
else()
  set(_output_dir "${CMAKE_CURRENT_BINARY_DIR}")
endif()

mabdi_bench_add_plugin(mabdi_octomap octomap_plugin.cpp)
include(${CMAKE_CURRENT_LIST_DIR}/octomap_link.cmake)
mabdi_octomap_link(mabdi_octomap)
set_target_properties(mabdi_octomap PROPERTIES LIBRARY_OUTPUT_DIRECTORY "${_output_dir}")
message(STATUS "libmabdi_octomap.so goes to ${_output_dir}")
