list(APPEND PHONEMENET_TEST_SOURCES unit/formats/test_arkit.cpp)
include(unit/formats/sources_binary.cmake)
include(unit/formats/sources_text.cmake)
