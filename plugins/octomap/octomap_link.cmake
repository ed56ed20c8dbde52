# OctoMap and the JSON library linked into a plugin target, its version compiled in: shared by the
# project's own build (../../CMakeLists.txt) and this folder's out-of-tree one (CMakeLists.txt).
function(mabdi_octomap_link target)
  if(TARGET octomap)
    # Imported targets: their include directories are SYSTEM ones, so OctoMap's warnings stay quiet.
    target_link_libraries(${target} PRIVATE octomap octomath)
  else()
    target_include_directories(${target} SYSTEM PRIVATE ${OCTOMAP_INCLUDE_DIRS})
    target_link_libraries(${target} PRIVATE ${OCTOMAP_LIBRARIES})
  endif()
  target_link_libraries(${target} PRIVATE nlohmann_json::nlohmann_json)
  target_compile_definitions(${target} PRIVATE MABDI_OCTOMAP_VERSION="${OCTOMAP_VERSION}")
  target_compile_options(${target} PRIVATE $<$<CXX_COMPILER_ID:GNU,Clang>:-Wall -Wextra>)
endfunction()
