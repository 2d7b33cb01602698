# Library `phonemenet`: core, formats, text, modules, config (the ground floor).
# train/, infer/ and export/ are the library `phonemenet_pipeline` (phonemenet/train/CMakeLists.txt).
# Each folder lists its own sources in sources.cmake (explicit lists, no globbing).
add_library(phonemenet STATIC)
add_library(phonemenet::phonemenet ALIAS phonemenet)
add_dependencies(phonemenet phonemenet_version_stamp)

include(${PROJECT_SOURCE_DIR}/cmake/EmbedResources.cmake)
include(resources.cmake)
phonemenet_embed_resources(OUTPUT ${PROJECT_BINARY_DIR}/generated/phonemenet_resources.cpp
                           ROOT ${PROJECT_SOURCE_DIR} FILES ${PHONEMENET_RESOURCES})
target_sources(phonemenet PRIVATE ${PROJECT_BINARY_DIR}/generated/phonemenet_resources.cpp)

include(core/sources.cmake)
include(formats/sources.cmake)
include(text/sources.cmake)
include(modules/sources.cmake)
include(config/sources.cmake)

target_include_directories(phonemenet PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>
  $<BUILD_INTERFACE:${PROJECT_BINARY_DIR}/generated>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(phonemenet
  PUBLIC torch yaml-cpp spdlog::spdlog nlohmann_json::nlohmann_json
  PRIVATE OpenMeshCore SndFile::sndfile SampleRate::samplerate Flite::Flite ${CMAKE_DL_LIBS})
# Sound output (`stream --play`) when ALSA's headers are present (libasound2-dev); without them the
# build still works and --play says what to install.
if(ALSA_FOUND)  # cmake/PhonemenetDependencies.cmake
  target_link_libraries(phonemenet PRIVATE ALSA::ALSA)
  set_source_files_properties(core/sound.cpp PROPERTIES COMPILE_DEFINITIONS PHONEMENET_HAVE_ALSA=1)
  message(STATUS "PhonemeNet: sound output through ALSA ${ALSA_VERSION_STRING}")
else()
  message(STATUS "PhonemeNet: no ALSA headers (libasound2-dev): stream --play is disabled")
endif()
phonemenet_warnings(phonemenet)
phonemenet_pch(phonemenet)
