# All third-party dependencies, found once. Also used (as a copy) by the installed
# phonemenetConfig.cmake so that downstream projects resolve the same targets.
find_package(Torch REQUIRED)
find_package(OpenMesh REQUIRED)          # Debian's OpenMesh ships no version file
find_package(yaml-cpp 0.7 REQUIRED)
find_package(spdlog REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(SndFile QUIET CONFIG)
if(NOT TARGET SndFile::sndfile)
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(PHONEMENET_SNDFILE REQUIRED IMPORTED_TARGET sndfile)
  add_library(SndFile::sndfile INTERFACE IMPORTED GLOBAL)
  target_link_libraries(SndFile::sndfile INTERFACE PkgConfig::PHONEMENET_SNDFILE)
endif()
# libsamplerate (speech input for the audio-driven baselines, formats/audio_input.cpp).
if(NOT TARGET SampleRate::samplerate)
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(PHONEMENET_SAMPLERATE REQUIRED IMPORTED_TARGET samplerate)
  add_library(SampleRate::samplerate INTERFACE IMPORTED GLOBAL)
  target_link_libraries(SampleRate::samplerate INTERFACE PkgConfig::PHONEMENET_SAMPLERATE)
endif()
find_package(Flite REQUIRED)
find_package(ZLIB REQUIRED)            # PNG writer (export/image.cpp)
# Sound output for `stream --play` (optional: without libasound2-dev, --play says what to install).
find_package(ALSA QUIET)
# The HTTP server of `phonemenet view`: Debian's split cpp-httplib (header + libcpp-httplib.so); its
# pkg-config flags carry the defines the library was built with.
if(NOT TARGET PkgConfig::PHONEMENET_HTTPLIB)
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(PHONEMENET_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
endif()
