# Google Benchmark programs; EXCLUDE_FROM_ALL (build with `cmake --build B --target bench_NAME`).
# Each links bench_main.cpp: main() with the CLI's malloc policy and BM_GemmCeiling (sgemm rate).
find_package(benchmark QUIET)
if(NOT benchmark_FOUND)
  message(STATUS "phonemenet: Google Benchmark not found; benchmarks disabled")
  return()
endif()
function(phonemenet_add_bench name)
  add_executable(${name} EXCLUDE_FROM_ALL ${ARGN} bench_main.cpp)
  target_link_libraries(${name} PRIVATE phonemenet_cli benchmark::benchmark)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
  phonemenet_warnings(${name})
endfunction()
include(sources.cmake)
