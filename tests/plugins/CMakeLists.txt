# The tests' plugins: MODULE libraries built as a user builds one (against mabdi_bench::plugin,
# only the entry exported), into build/tests/plugins/.
set(MABDI_TEST_PLUGIN_DIR ${CMAKE_BINARY_DIR}/tests/plugins PARENT_SCOPE)
function(mabdi_test_plugin name)
  add_library(${name} MODULE ${ARGN})
  target_link_libraries(${name} PRIVATE mabdi_bench::plugin)
  set_target_properties(${name} PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests/plugins
                        C_VISIBILITY_PRESET hidden CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
  target_link_options(${name} PRIVATE -Wl,--exclude-libs,ALL)
endfunction()
mabdi_test_plugin(mabdi_faulty faulty.c)
target_compile_options(mabdi_faulty PRIVATE -Wall -Wextra -Wpedantic -std=c99)
mabdi_test_plugin(mabdi_wrong_abi wrong_abi.c)
mabdi_test_plugin(mabdi_no_entry no_entry.c)
# The built-in append mapper behind the ABI (the round trip).
mabdi_test_plugin(mabdi_append_abi append_abi.cpp)
target_link_libraries(mabdi_append_abi PRIVATE mabdi_baselines mabdi_warnings)
add_custom_target(mabdi_test_plugins DEPENDS mabdi_faulty mabdi_wrong_abi mabdi_no_entry mabdi_append_abi)
