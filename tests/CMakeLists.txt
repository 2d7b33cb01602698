# Test binaries: one per library area, one ctest per binary (each process pays ~0.65 s
# to load libtorch). Each area lists its files in tests/unit/<area>/sources.cmake.
find_package(GTest REQUIRED)

add_library(phonemenet_test_main STATIC test_main.cpp)
target_link_libraries(phonemenet_test_main PUBLIC GTest::gtest GTest::gmock phonemenet)
target_include_directories(phonemenet_test_main PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(phonemenet_test_main PRIVATE PHONEMENET_TEST_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}"
                           PHONEMENET_TEST_BIN="$<TARGET_FILE:phonemenet_exe>")
target_link_libraries(phonemenet_test_main PUBLIC phonemenet_cli)
phonemenet_warnings(phonemenet_test_main)

set(PHONEMENET_TEST_ENV
  "PHONEMENET_TEST_DATA=${CMAKE_CURRENT_SOURCE_DIR}/data"
  "PHONEMENET_SOURCE_DIR=${PROJECT_SOURCE_DIR}"
  "PHONEMENET_SHARED_DIR=${PROJECT_SOURCE_DIR}/../shared"
  "PHONEMENET_BIN=$<TARGET_FILE:phonemenet_exe>"
  "PHONEMENET_PYTHON=/usr/bin/python3"
  "OMP_NUM_THREADS=1")

# phonemenet_add_test(name LABELS l1 l2 SOURCES a.cpp b.cpp LIBS extra)
function(phonemenet_add_test name)
  cmake_parse_arguments(ARG "" "" "LABELS;SOURCES;LIBS" ${ARGN})
  if(NOT ARG_SOURCES)
    return()
  endif()
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE phonemenet_test_main phonemenet_cli ${ARG_LIBS})
  phonemenet_warnings(${name})
  add_dependencies(${name} phonemenet_exe)
  add_test(NAME ${name} COMMAND ${name})
  set_tests_properties(${name} PROPERTIES LABELS "${ARG_LABELS}" ENVIRONMENT "${PHONEMENET_TEST_ENV}"
                       TIMEOUT 900)
endfunction()

foreach(area core formats text datasets modules train evaluation baselines)
  set(PHONEMENET_TEST_SOURCES)
  set(PHONEMENET_TEST_LIBS)
  include(unit/${area}/sources.cmake)
  phonemenet_add_test(unit_${area} LABELS unit SOURCES ${PHONEMENET_TEST_SOURCES} LIBS ${PHONEMENET_TEST_LIBS})
endforeach()

set(PHONEMENET_TEST_SOURCES)
set(PHONEMENET_TEST_LIBS)
include(integration/sources.cmake)
phonemenet_add_test(integration LABELS integration SOURCES ${PHONEMENET_TEST_SOURCES} LIBS ${PHONEMENET_TEST_LIBS})

# The Python converters run no code from the files they read (scripts/safe_pickle.py); 77: no torch/numpy.
add_test(NAME converters_security
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/reference/test_converters_security.py)
set_tests_properties(converters_security PROPERTIES LABELS "unit" ENVIRONMENT "${PHONEMENET_TEST_ENV}"
                     SKIP_RETURN_CODE 77 TIMEOUT 600)

# The installed CMake package works for a downstream project.
add_test(NAME install_downstream
         COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${PROJECT_BINARY_DIR} -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/downstream
                 -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/downstream_work -DGENERATOR=${CMAKE_GENERATOR}
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/downstream/run.cmake)
set_tests_properties(install_downstream PROPERTIES LABELS "integration" TIMEOUT 600)

# `phonemenet view` in headless Chromium (tests/browser/viewer.test.mjs; skipped when it is absent).
if(NOT PHONEMENET_VIEWER_BUILT AND "$ENV{PHONEMENET_REQUIRE_DEPENDENCIES}" STREQUAL "1")
  message(FATAL_ERROR "PHONEMENET_REQUIRE_DEPENDENCIES=1 (.ci/run) but the viewer page is not built, so "
                      "viewer_browser would not run: install node and npm (scripts/setup.sh)")
endif()
if(PHONEMENET_VIEWER_BUILT)
  add_test(NAME viewer_browser COMMAND ${PHONEMENET_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/browser/viewer.test.mjs)
  set_tests_properties(viewer_browser PROPERTIES LABELS "integration;browser" SKIP_RETURN_CODE 77 TIMEOUT 300
                       ENVIRONMENT "${PHONEMENET_TEST_ENV};PHONEMENET_VIEWER_NPM=${PROJECT_BINARY_DIR}/viewer_npm")
endif()

if(PHONEMENET_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
if(PHONEMENET_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()
