list(APPEND PHONEMENET_TEST_SOURCES unit/train/test_export.cpp)
