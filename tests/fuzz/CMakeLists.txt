# libFuzzer targets, one per codec. Configure with clang and build only what you need:
#   CC=clang CXX=clang++ cmake -S . -B build/fuzz -G Ninja -DPHONEMENET_BUILD_FUZZERS=ON
#   cmake --build build/fuzz --target fuzz_npy && build/fuzz/bin/fuzz_npy -max_total_time=60
# The codecs are compiled again with ASan + fuzzer coverage (not the whole library).
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(WARNING "phonemenet: fuzzers need clang (CXX=clang++); skipped")
  return()
endif()
set(_pn_fuzz_flags -fsanitize=address,undefined -fno-sanitize-recover=undefined)
include(${PROJECT_SOURCE_DIR}/phonemenet/formats/codec_sources.cmake)  # the library's own codec list
list(TRANSFORM PHONEMENET_CODEC_SOURCES PREPEND ${PROJECT_SOURCE_DIR}/phonemenet/)
add_library(phonemenet_codecs_fuzz STATIC
  ${PROJECT_SOURCE_DIR}/phonemenet/core/bytes.cpp
  ${PROJECT_SOURCE_DIR}/phonemenet/core/output.cpp
  ${PROJECT_SOURCE_DIR}/phonemenet/core/errors.cpp
  ${PROJECT_SOURCE_DIR}/phonemenet/core/strings.cpp
  ${PHONEMENET_CODEC_SOURCES})
set_target_properties(phonemenet_codecs_fuzz PROPERTIES UNITY_BUILD OFF)
target_include_directories(phonemenet_codecs_fuzz PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_options(phonemenet_codecs_fuzz PRIVATE ${_pn_fuzz_flags} -fsanitize=fuzzer-no-link)
target_link_libraries(phonemenet_codecs_fuzz PUBLIC torch nlohmann_json::nlohmann_json OpenMeshCore SndFile::sndfile)
function(phonemenet_add_fuzzer name)
  add_executable(${name} EXCLUDE_FROM_ALL ${ARGN})
  target_compile_options(${name} PRIVATE ${_pn_fuzz_flags} -fsanitize=fuzzer)
  target_link_options(${name} PRIVATE ${_pn_fuzz_flags} -fsanitize=fuzzer)
  target_link_libraries(${name} PRIVATE phonemenet_codecs_fuzz)
endfunction()
include(sources.cmake)
