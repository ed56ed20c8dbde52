foreach(name bench_sensor bench_mappers)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE mabdi_harness benchmark::benchmark mabdi_warnings)
endforeach()
