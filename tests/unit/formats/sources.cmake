list(APPEND PHONEMENET_TEST_SOURCES unit/formats/test_arkit.cpp)
include(unit/formats/sources_binary.cmake)
include(unit/formats/sources_text.cmake)
list(APPEND PHONEMENET_TEST_SOURCES unit/formats/test_glb_reader.cpp unit/formats/test_livelink_hostile.cpp
     unit/formats/test_codec_sizes.cpp)
