cmake_minimum_required(VERSION 3.25)
project(phonemenet VERSION 0.1.0 LANGUAGES C CXX
        DESCRIPTION "Text-driven 3D facial animation (PhonemeNet) on LibTorch")

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")

option(PHONEMENET_WERROR "Treat warnings in our targets as errors" OFF)
option(PHONEMENET_PCH "Precompile LibTorch headers (fast edit loop, slower clean build)" OFF)
option(PHONEMENET_BUILD_TESTS "Build the GoogleTest binaries" ON)
option(PHONEMENET_BUILD_BENCHMARKS "Define the Google Benchmark targets (EXCLUDE_FROM_ALL)" ON)
option(PHONEMENET_BUILD_FUZZERS "Build libFuzzer targets (needs clang)" OFF)
option(PHONEMENET_NCCL "Data-parallel training with NCCL (needs a CUDA libtorch built with it)" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

find_program(PHONEMENET_CCACHE ccache)
if(PHONEMENET_CCACHE AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  set(CMAKE_C_COMPILER_LAUNCHER "${PHONEMENET_CCACHE}")
  set(CMAKE_CXX_COMPILER_LAUNCHER "${PHONEMENET_CCACHE}")
  message(STATUS "phonemenet: using ccache ${PHONEMENET_CCACHE}")
endif()

include(PhonemenetDependencies)

include(GNUInstallDirs)
set(PHONEMENET_RUNTIME_DIR "${CMAKE_BINARY_DIR}/bin")
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY "${PHONEMENET_RUNTIME_DIR}")

# Warnings for our own targets only (third-party headers arrive as -isystem).
function(phonemenet_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic)
  if(PHONEMENET_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

function(phonemenet_pch target)
  if(PHONEMENET_PCH)
    target_precompile_headers(${target} PRIVATE <torch/nn/module.h> <torch/nn/modules/linear.h>
                              <torch/types.h> <string> <vector>)
  endif()
endfunction()

# A library of ours: STATIC with warnings and optional PCH; INTERFACE while it has no
# sources yet (so later issues only add file names). Usage:
#   phonemenet_add_library(name alias_suffix "src1.cpp;src2.cpp" PUBLIC a b PRIVATE c)
function(phonemenet_add_library name alias sources)
  cmake_parse_arguments(ARG "" "" "PUBLIC;PRIVATE" ${ARGN})
  if(sources)
    add_library(${name} STATIC ${sources})
    target_link_libraries(${name} PUBLIC ${ARG_PUBLIC} PRIVATE ${ARG_PRIVATE})
    phonemenet_warnings(${name})
    phonemenet_pch(${name})
  else()
    add_library(${name} INTERFACE)
    target_link_libraries(${name} INTERFACE ${ARG_PUBLIC})
  endif()
  add_library(phonemenet::${alias} ALIAS ${name})
endfunction()

# Build-time version stamp (git describe), rewritten only when it changes.
add_custom_target(phonemenet_version_stamp
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}
          -DOUTPUT=${CMAKE_BINARY_DIR}/generated/phonemenet/core/version_stamp.h
          -DPROJECT_VERSION=${PROJECT_VERSION}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/cmake/VersionStamp.cmake
  BYPRODUCTS ${CMAKE_BINARY_DIR}/generated/phonemenet/core/version_stamp.h
  COMMENT "phonemenet: version stamp")

# Library layering, lowest first; each links only the ones before it (never the reverse):
#   phonemenet            core/ formats/ text/ modules/ config/   (no datasets, no files in modules/)
#   phonemenet_datasets   datasets/ (+ datasets/synthetic/)       rigs, corpora, splits, cache
#   phonemenet_pipeline   phonemenet/{train,infer,export,bench}/  model families, trainers, inference, exporters, benchmarks
#   phonemenet_evaluation evaluation/                             metrics (tensors only), evaluator, reports
#   phonemenet_view       phonemenet/view/                        the viewer's session and HTTP server (links phonemenet)
#   phonemenet_cli        phonemenet/cli/                         commands; the `phonemenet` executable on top
add_subdirectory(phonemenet)
add_subdirectory(datasets)
add_subdirectory(phonemenet/train)
add_subdirectory(evaluation)
add_subdirectory(phonemenet/view)
add_subdirectory(phonemenet/cli)

if(PHONEMENET_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

include(PhonemenetInstall)
