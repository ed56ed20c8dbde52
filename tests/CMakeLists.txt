include(GoogleTest)
add_subdirectory(plugins)
set(MABDI_TEST_SOURCES
  test_core.cpp
  test_sensor.cpp
  test_scene.cpp
  test_mabdi.cpp
  test_adaptive.cpp
  test_tsdf.cpp
  test_harness.cpp
  test_tum.cpp
  test_quality.cpp
  test_sampled.cpp
  test_vertex_update.cpp
  test_motion.cpp
  test_front_end.cpp
  test_render.cpp
  test_cells.cpp
  test_real_sensor.cpp
  test_structured_light.cpp
  test_plugin.cpp
  test_calibration.cpp)
foreach(src ${MABDI_TEST_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE mabdi_harness GTest::gtest_main mabdi_warnings)
  target_compile_definitions(${name} PRIVATE MABDI_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
                             MABDI_TEST_PLUGIN_DIR="${MABDI_TEST_PLUGIN_DIR}")
  # A hung test fails after two minutes instead of stalling CI.
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)
endforeach()
add_dependencies(test_plugin mabdi_test_plugins)
# Every shipped suite loads with its mappers: peers' Open3D method is a Python class.
if(MABDI_BUILD_PYTHON)
  target_link_libraries(test_harness PRIVATE mabdi_python_host)
endif()

# Python (src/python/): the host's views and counts (GoogleTest, an embedded interpreter), the
# module from Debian's python3, and Python methods through the harness.
if(MABDI_BUILD_PYTHON)
  add_executable(test_python test_python.cpp)
  target_link_libraries(test_python PRIVATE mabdi_python_host GTest::gtest_main mabdi_warnings)
  target_compile_definitions(test_python PRIVATE MABDI_TEST_PYTHON_DIR="${CMAKE_CURRENT_SOURCE_DIR}/python")
  gtest_discover_tests(test_python DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)
  add_test(NAME python_module COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/python/test_module.py)
  set_tests_properties(python_module PROPERTIES TIMEOUT 300 ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python")
  add_test(NAME python_methods COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/python/test_harness.py
           $<TARGET_FILE:mabdi-bench> ${CMAKE_CURRENT_SOURCE_DIR}/data)
  set_tests_properties(python_methods PROPERTIES TIMEOUT 300)
endif()

add_test(NAME cli_end_to_end COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli_test.sh $<TARGET_FILE:mabdi-bench> ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(cli_end_to_end PROPERTIES TIMEOUT 300)

# Every reader of outside data replays its fuzz corpus and crash reproducers (tests/fuzz/).
add_subdirectory(fuzz)

# SIGKILL at random points (every file left must be whole) and SIGINT mid-run (interrupted runs).
add_test(NAME kill_and_interrupt COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/kill_test.sh $<TARGET_FILE:mabdi-bench>
         ${CMAKE_CURRENT_SOURCE_DIR}/data ${CMAKE_SOURCE_DIR}/tools 20)
set_tests_properties(kill_and_interrupt PROPERTIES TIMEOUT 600)

# A one-node Slurm cluster of the test's own (munged, slurmctld, slurmd) runs a grid through
# `mabdi-bench slurm`; its merged counts must equal a local run's (tests/slurm_test.sh).
add_test(NAME slurm_cluster COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/slurm_test.sh $<TARGET_FILE:mabdi-bench> ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(slurm_cluster PROPERTIES TIMEOUT 900)

# index.html opened in headless Chromium, offline: the table, its rows and every image.
add_test(NAME html_report_chromium COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/html_test.sh $<TARGET_FILE:mabdi-bench> ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(html_report_chromium PROPERTIES TIMEOUT 300)

# Plugins from the command line: isolation (a crash, an abort, a loop), the append round trip, one
# cell one writer, a changed plugin's key, bad plugins and parameters (tests/plugin_test.sh).
add_test(NAME plugin_isolation COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/plugin_test.sh $<TARGET_FILE:mabdi-bench>
         ${CMAKE_CURRENT_SOURCE_DIR}/data ${MABDI_TEST_PLUGIN_DIR} ${CMAKE_SOURCE_DIR}/tools)
set_tests_properties(plugin_isolation PROPERTIES TIMEOUT 600)

# Out-of-tree plugin builds: the example against the installed files, OctoMap's against the
# build tree, then OctoMap on a box (tests/plugin_build_test.sh).
add_test(NAME plugin_builds COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/plugin_build_test.sh ${CMAKE_BINARY_DIR} ${CMAKE_SOURCE_DIR}
         ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(plugin_builds PROPERTIES TIMEOUT 900)
