cmake_minimum_required(VERSION 3.25)
project(mabdi_bench VERSION 0.1.0 LANGUAGES C CXX)
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

option(MABDI_BUILD_TESTS "Build the GoogleTest suite" ON)
option(MABDI_BUILD_BENCH "Build the Google Benchmark microbenchmarks" ON)
# Python (src/python/, pybind11 from Debian's pybind11-dev): the module mabdi_bench in build/python/
# and Python methods in suites ("python": "FILE.py:Class"). .ci/run's sanitizer build turns it off.
option(MABDI_BUILD_PYTHON "Build the Python module and the Python method host" ON)
# Sanitizers for the whole build, e.g. -DMABDI_SANITIZE=address,undefined (.ci/run builds the
# tests a second time so, in build-asan/).
set(MABDI_SANITIZE "" CACHE STRING "Comma-separated -fsanitize= list (empty: none)")
if(MABDI_SANITIZE)
  add_compile_options(-fsanitize=${MABDI_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${MABDI_SANITIZE})
endif()
# libFuzzer targets only (clang, with MABDI_SANITIZE; tools/fuzz.sh builds them in build-fuzz/).
option(MABDI_FUZZ "Build the libFuzzer targets instead of the tests" OFF)
if(MABDI_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
# No forced build type: the README passes -DCMAKE_BUILD_TYPE=Release.
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
# Position-independent code everywhere: a plugin may link the built-in mappers (the append round
# trip, tests/plugins/). Without semantic interposition the compiler inlines and binds calls as
# it does for an executable.
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
# Installed, the program finds its libraries beside bin/, and they each other (install(), below).
set(CMAKE_INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR};$ORIGIN")
add_compile_options($<$<COMPILE_LANG_AND_ID:CXX,GNU>:-fno-semantic-interposition>)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

# TBB's own config first: OpenVDB's module folder ships a FindTBB.cmake that would shadow it.
find_package(TBB CONFIG REQUIRED)
find_package(embree 3 CONFIG REQUIRED)
find_package(Eigen3 CONFIG REQUIRED)
find_package(nlohmann_json CONFIG REQUIRED)
find_package(OpenMesh CONFIG REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(PNG REQUIRED)
list(APPEND CMAKE_MODULE_PATH /usr/lib/x86_64-linux-gnu/cmake/OpenVDB)
find_package(OpenVDB REQUIRED)
find_package(CGAL CONFIG REQUIRED)

# Warnings for the project's own targets only; dependency headers come in as SYSTEM includes.
add_library(mabdi_warnings INTERFACE)
# -Wno-maybe-uninitialized: GCC 12 reports false positives inside OpenMesh's property templates
# (std::vector<VectorT>::push_back inlined from its headers into every unit that grows a mesh).
target_compile_options(mabdi_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wno-unused-parameter
                       $<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>)

# Git revision and compiler for report context.
execute_process(COMMAND git rev-parse --short HEAD WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
                OUTPUT_VARIABLE MABDI_GIT_SHA OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(NOT MABDI_GIT_SHA)
  set(MABDI_GIT_SHA "unknown")
endif()

# ---- core: types, mesh container, errors, Mapper interface ----
add_library(mabdi_core
  src/core/atomic_file.cpp
  src/core/errors.cpp
  src/core/hash.cpp
  src/core/interrupt.cpp
  src/core/json_util.cpp
  src/core/key_counts.cpp
  src/core/mesh.cpp
  src/core/png_io.cpp
  src/core/process.cpp
  src/core/sigma_model.cpp
  src/core/types.cpp)
target_include_directories(mabdi_core PUBLIC ${CMAKE_SOURCE_DIR}/src)
target_link_libraries(mabdi_core PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json OpenMeshCore PNG::PNG
                      PRIVATE mabdi_warnings)
# OpenMesh's config does not mark its headers SYSTEM; do it here so its warnings stay quiet.
get_target_property(_om_inc OpenMeshCore INTERFACE_INCLUDE_DIRECTORIES)
if(_om_inc)
  set_target_properties(OpenMeshCore PROPERTIES INTERFACE_SYSTEM_INCLUDE_DIRECTORIES "${_om_inc}")
endif()
target_compile_definitions(mabdi_core PUBLIC _USE_MATH_DEFINES)


# ---- sensor: the Embree wrapper (ray_*.cpp, the only includers of embree3/: embree_scene.hpp), noise, trajectories, sensor ----
add_library(mabdi_sensor
  src/sensor/ray_scene.cpp
  src/sensor/ray_render.cpp
  src/sensor/ray_queries.cpp
  src/sensor/noise.cpp
  src/sensor/trajectory.cpp
  src/sensor/depth_sensor.cpp)
target_link_libraries(mabdi_sensor PUBLIC mabdi_core TBB::tbb PRIVATE embree mabdi_warnings)

# ---- scene files ----
add_library(mabdi_scene
  src/scene/scene.cpp
  src/scene/primitives.cpp
  src/scene/tum_reader.cpp)
target_link_libraries(mabdi_scene PUBLIC mabdi_sensor PRIVATE mabdi_warnings)
target_compile_definitions(mabdi_scene PUBLIC MABDI_SCENE_DIR="${CMAKE_SOURCE_DIR}/scenes")

# ---- calibration from the frames: a recording's noise, quantisation, clock offset and pose error ----
add_library(mabdi_calib
  src/calib/noise_fit.cpp
  src/calib/quantisation.cpp
  src/calib/frame_pairs.cpp
  src/calib/clock_offset.cpp
  src/calib/pose_error.cpp
  src/calib/calibrate.cpp)
target_link_libraries(mabdi_calib PUBLIC mabdi_scene PRIVATE mabdi_warnings)

# ---- MABDI: one file per stage; CGAL (Delaunay) only in the sampled triangulation's unit ----
add_library(mabdi_sampled OBJECT src/mabdi/triangulate_sampled.cpp)
target_link_libraries(mabdi_sampled PUBLIC mabdi_sensor PRIVATE CGAL::CGAL mabdi_warnings)
add_library(mabdi_method
  src/mabdi/clean_input.cpp
  src/mabdi/expected_depth.cpp
  src/mabdi/classify.cpp
  src/mabdi/classify_adaptive.cpp
  src/mabdi/cracks.cpp
  src/mabdi/feature_image.cpp
  src/mabdi/triangulate.cpp
  src/mabdi/sampled_domain.cpp
  src/mabdi/map_update.cpp
  src/mabdi/map_mesh.cpp
  src/mabdi/map_rays.cpp
  src/mabdi/map_remove.cpp
  src/mabdi/vertex_update.cpp
  src/mabdi/vertex_filter.cpp
  src/mabdi/evidence.cpp
  src/mabdi/mabdi_params.cpp
  src/mabdi/mabdi_mapper.cpp
  src/mabdi/front_end.cpp
  $<TARGET_OBJECTS:mabdi_sampled>)
target_link_libraries(mabdi_method PUBLIC mabdi_sensor PRIVATE CGAL::CGAL mabdi_warnings)

# ---- baselines: append everything; the TSDF is the only includer of openvdb/ ----
add_library(mabdi_baselines
  baselines/append_mapper.cpp
  baselines/tsdf_mapper.cpp
  baselines/tsdf_integrate.cpp
  baselines/tsdf_mesh_full.cpp
  baselines/tsdf_mesh_incremental.cpp)
target_include_directories(mabdi_baselines PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(mabdi_baselines PUBLIC mabdi_method PRIVATE OpenVDB::openvdb mabdi_warnings)

# ---- plugin ABI: the C header that plugins build against (installed), and the host that loads
# them (the only includer of dlfcn.h) ----
set(MABDI_PLUGIN_ABI_VERSION 1)
add_library(mabdi_plugin_abi INTERFACE)
target_include_directories(mabdi_plugin_abi INTERFACE $<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}/src/plugin/abi>
                           $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
set_target_properties(mabdi_plugin_abi PROPERTIES EXPORT_NAME plugin)
add_library(mabdi_bench::plugin ALIAS mabdi_plugin_abi)
add_library(mabdi_plugin src/plugin/plugin_host.cpp)
target_link_libraries(mabdi_plugin PUBLIC mabdi_core mabdi_plugin_abi PRIVATE ${CMAKE_DL_LIBS} mabdi_warnings)
# A bare plugin name N is libmabdi_N.so on $MABDI_PLUGIN_PATH, then here (tools/bootstrap.sh
# builds OctoMap's plugin into it).
set(MABDI_PLUGIN_DIR ${CMAKE_BINARY_DIR}/plugins)
target_compile_definitions(mabdi_plugin PRIVATE MABDI_PLUGIN_DIR="${MABDI_PLUGIN_DIR}")

# ---- OctoMap's method plugin (plugins/octomap, the only includer of octomap/), built with the
# project into MABDI_PLUGIN_DIR, where a suite's bare "octomap" finds it; the same sources also
# build out of the tree against the package (plugins/octomap/CMakeLists.txt, tests/plugin_build_test.sh) ----
option(MABDI_BUILD_OCTOMAP "Build OctoMap's method plugin (Debian's liboctomap-dev)" ON)
if(MABDI_BUILD_OCTOMAP)
  find_package(octomap QUIET)
  if(octomap_FOUND)
    add_library(mabdi_octomap MODULE plugins/octomap/octomap_plugin.cpp)
    target_link_libraries(mabdi_octomap PRIVATE mabdi_plugin_abi)
    include(${CMAKE_SOURCE_DIR}/plugins/octomap/octomap_link.cmake)
    mabdi_octomap_link(mabdi_octomap)
    # As mabdi_bench_add_plugin builds one: only the entry exported, static libraries its own.
    set_target_properties(mabdi_octomap PROPERTIES C_VISIBILITY_PRESET hidden CXX_VISIBILITY_PRESET hidden
                          VISIBILITY_INLINES_HIDDEN ON LIBRARY_OUTPUT_DIRECTORY ${MABDI_PLUGIN_DIR})
    target_link_options(mabdi_octomap PRIVATE -Wl,--exclude-libs,ALL)
  else()
    message(WARNING "OctoMap not found (apt-get install liboctomap-dev): the suites that name the plugin octomap (peers) will not run")
  endif()
endif()

# ---- harness ----
add_library(mabdi_harness
  src/harness/config/registry.cpp
  src/harness/config/suite.cpp
  src/harness/sweep/cells.cpp
  src/harness/sweep/merge.cpp
  src/harness/sweep/compare.cpp
  src/harness/sweep/slurm.cpp
  src/harness/run/runner.cpp
  src/harness/run/run_report.cpp
  src/harness/run/suite_runner.cpp
  src/harness/outputs/report.cpp
  src/harness/outputs/sysinfo.cpp
  src/harness/outputs/export.cpp
  src/harness/run/frame_source.cpp
  src/harness/figures/quality.cpp
  src/harness/outputs/render.cpp
  src/harness/outputs/pictures.cpp
  src/harness/figures/scene_truth.cpp
  src/harness/run/twin.cpp
  src/harness/run/isolate.cpp
  src/harness/outputs/plots.cpp)
target_link_libraries(mabdi_harness PUBLIC mabdi_scene mabdi_calib mabdi_baselines mabdi_plugin PRIVATE mabdi_warnings)
target_compile_definitions(mabdi_harness PUBLIC
  MABDI_VERSION="${PROJECT_VERSION}"
  MABDI_GIT_SHA="${MABDI_GIT_SHA}"
  MABDI_BUILD_TYPE="${CMAKE_BUILD_TYPE}"
  MABDI_TOOLS_DIR="${CMAKE_SOURCE_DIR}/tools"
  MABDI_SUITE_DIR="${CMAKE_SOURCE_DIR}/scenes/suites")

# ---- Python: pybind11 and Python.h only in src/python/ ----
if(MABDI_BUILD_PYTHON)
  # Debian's interpreter (/usr/bin/python3), not another python3 earlier on PATH: its libpython is
  # what the host embeds, its numpy and Open3D what Python methods import.
  set(Python_EXECUTABLE /usr/bin/python3)
  set(PYBIND11_FINDPYTHON ON)
  find_package(Python 3 COMPONENTS Interpreter Development.Module Development.Embed REQUIRED)
  find_package(pybind11 CONFIG REQUIRED)
  # The host of Python methods. libpython is linked into the executables that use it only: inside
  # python3 (the module) the interpreter is the process's own, and a second libpython would be a
  # second interpreter.
  add_library(mabdi_python_host STATIC
    src/python/host/interpreter.cpp
    src/python/host/python_class.cpp
    src/python/host/python_mapper.cpp)
  target_link_libraries(mabdi_python_host PUBLIC mabdi_harness PRIVATE pybind11::pybind11 mabdi_warnings)
  target_link_libraries(mabdi_python_host INTERFACE $<$<STREQUAL:$<TARGET_PROPERTY:TYPE>,EXECUTABLE>:Python::Python>)
  target_compile_definitions(mabdi_python_host PUBLIC MABDI_WITH_PYTHON=1)
  # pybind11 keeps its types hidden; so do the host's, which hold them.
  set_target_properties(mabdi_python_host PROPERTIES CXX_VISIBILITY_PRESET hidden)
  # The module: `import mabdi_bench` with PYTHONPATH=build/python.
  pybind11_add_module(mabdi_bench_python MODULE NO_EXTRAS src/python/module/module.cpp)
  set_target_properties(mabdi_bench_python PROPERTIES OUTPUT_NAME mabdi_bench LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/python)
  target_link_libraries(mabdi_bench_python PRIVATE mabdi_harness mabdi_warnings)
  target_compile_definitions(mabdi_bench_python PRIVATE MABDI_EXECUTABLE="$<TARGET_FILE:mabdi-bench>")
endif()

add_executable(mabdi-bench src/app/main.cpp src/app/simulate.cpp src/app/calibrate.cpp)
target_link_libraries(mabdi-bench PRIVATE mabdi_harness CLI11::CLI11 mabdi_warnings)
if(MABDI_BUILD_PYTHON)
  target_link_libraries(mabdi-bench PRIVATE mabdi_python_host)
  add_dependencies(mabdi_bench_python mabdi-bench)
endif()

# ---- the package a plugin builds against: find_package(mabdi_bench) from the install prefix, or
# from this build tree (-Dmabdi_bench_DIR=build) ----
# The program with its libraries (shared in this build: CGAL's config turns BUILD_SHARED_LIBS on).
install(TARGETS mabdi-bench RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS mabdi_core mabdi_sensor mabdi_scene mabdi_calib mabdi_method mabdi_baselines mabdi_plugin mabdi_harness
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(TARGETS mabdi_plugin_abi EXPORT mabdi_benchTargets)
install(FILES src/plugin/abi/mabdi_bench/plugin.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/mabdi_bench)
install(EXPORT mabdi_benchTargets NAMESPACE mabdi_bench:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/mabdi_bench)
export(EXPORT mabdi_benchTargets NAMESPACE mabdi_bench:: FILE ${CMAKE_BINARY_DIR}/mabdi_benchTargets.cmake)
write_basic_package_version_file(${CMAKE_BINARY_DIR}/mabdi_benchConfigVersion.cmake COMPATIBILITY SameMajorVersion)
set(MABDI_CONFIG_PLUGIN_DIR ${MABDI_PLUGIN_DIR})
set(MABDI_CONFIG_EXECUTABLE ${CMAKE_BINARY_DIR}/bin/mabdi-bench)
configure_package_config_file(cmake/mabdi_benchConfig.cmake.in ${CMAKE_BINARY_DIR}/mabdi_benchConfig.cmake
                              INSTALL_DESTINATION ${CMAKE_BINARY_DIR})
# The installed package's paths from its own location (any --prefix): evaluated when it is loaded.
set(MABDI_CONFIG_PLUGIN_DIR "\${PACKAGE_PREFIX_DIR}/${CMAKE_INSTALL_LIBDIR}/mabdi_bench/plugins")
set(MABDI_CONFIG_EXECUTABLE "\${PACKAGE_PREFIX_DIR}/${CMAKE_INSTALL_BINDIR}/mabdi-bench")
configure_package_config_file(cmake/mabdi_benchConfig.cmake.in ${CMAKE_BINARY_DIR}/install/mabdi_benchConfig.cmake
                              INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/mabdi_bench)
install(FILES ${CMAKE_BINARY_DIR}/install/mabdi_benchConfig.cmake ${CMAKE_BINARY_DIR}/mabdi_benchConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/mabdi_bench)

if(MABDI_FUZZ)
  add_subdirectory(tests/fuzz)
elseif(MABDI_BUILD_TESTS)
  find_package(GTest CONFIG REQUIRED)
  enable_testing()
  add_subdirectory(tests)
endif()
if(MABDI_BUILD_BENCH)
  find_package(benchmark CONFIG REQUIRED)
  add_subdirectory(bench)
endif()
