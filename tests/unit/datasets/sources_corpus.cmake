list(APPEND PHONEMENET_TEST_SOURCES unit/datasets/test_corpus.cpp)
