list(APPEND PHONEMENET_TEST_SOURCES unit/modules/test_text_encoder.cpp)
